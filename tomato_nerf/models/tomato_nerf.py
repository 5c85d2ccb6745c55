"""Tomato-NeRF (paper section III): hash-grid plant field, proposal sampler, RGB + silhouette + density +
smoothness losses, trained on multiscale rays.

What the model builds depends on what the scene carries ("model only what a scene requires"):

==================  ===========================================  ==========================================
scene has           plant field covers                           background
==================  ===========================================  ==========================================
masks, far bg       the tight plant box (visual hull / SfM pts)   direction-only field
masks, near bg      the tight plant box                          a small contracted 3D field around the box
                                                                 (+ the direction-only field beyond it)
RGBA images         the object box from the alpha hull            nerfstudio's random-colour blending
neither             the whole scene, L-inf contracted            last sample (as nerfacto)
==================  ===========================================  ==========================================

Far or near is the scene model's ``background`` (the images' direction-consistency test,
:mod:`tomato_nerf.data.background_depth`); ``background_model`` overrides it.

What the scene carries is the :class:`~tomato_nerf.data.scene_model.SceneModel` decided once per scene and
stored with the run (``metadata["scene_model"]``). The silhouette loss needs masks, the sparse-depth term
needs SfM depth; each is off when its data is missing, and :meth:`TomatoNeRFModel.populate_modules` logs
once which parts are on and why.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple, Type

import numpy as np
import torch
from jaxtyping import Float
from torch import Tensor
from torch.nn import Parameter

from nerfstudio.cameras.rays import RayBundle, RaySamples
from nerfstudio.engine.callbacks import TrainingCallback, TrainingCallbackAttributes, TrainingCallbackLocation
from nerfstudio.field_components.field_heads import FieldHeadNames
from nerfstudio.field_components.spatial_distortions import SceneContraction
from nerfstudio.model_components.losses import distortion_loss, interlevel_loss
from nerfstudio.model_components.ray_samplers import ProposalNetworkSampler, UniformSampler
from nerfstudio.model_components.renderers import AccumulationRenderer, DepthRenderer, NormalsRenderer, RGBRenderer
from nerfstudio.model_components.scene_colliders import AABBBoxCollider, NearFarCollider
from nerfstudio.model_components.shaders import NormalsShader
from nerfstudio.models.base_model import Model
from nerfstudio.utils.rich_utils import CONSOLE

from tomato_nerf.data.scene_model import SceneModel
from tomato_nerf.errors import nerfstudio_boundary
from tomato_nerf.fields.background_field import DirectionalBackgroundField
from tomato_nerf.fields.plant_field import PlantField, PositionNormalizer, ProposalDensityField, choose_implementation
from tomato_nerf.model_components.losses import (
    density_mse_loss,
    silhouette_loss,
    smoothness_loss,
    sparse_depth_loss,
    weighted_mse,
)
from tomato_nerf.model_components.background_volume import BackgroundVolume
from tomato_nerf.model_components.rendering import depth_at_fraction, optical_depth, render_weights
from tomato_nerf.models.active_parts import describe_active_parts
from tomato_nerf.models.evaluation import rgb_eval_metrics_and_images
from tomato_nerf.models.export_guard import check_point_cloud_export
from tomato_nerf.models.tomato_nerf_settings import TomatoNeRFSettings


@dataclass
class TomatoNeRFModelConfig(TomatoNeRFSettings):
    """Tomato-NeRF; the presets in method_configs.py differ only in these values (:class:`TomatoNeRFSettings`)."""

    _target: Type = field(default_factory=lambda: TomatoNeRFModel)


class TomatoNeRFModel(Model):
    """Proposal sampler -> plant field -> volume rendering over a background (see module docstring)."""

    config: TomatoNeRFModelConfig

    # ----------------------------------------------------------------------------------------------------
    # construction
    def populate_modules(self) -> None:
        scene_model: Optional[SceneModel] = (self.kwargs.get("metadata") or {}).get("scene_model")
        self.scene_model = scene_model
        plant_box = scene_model.plant_scene_box() if scene_model is not None else None
        self.has_masks = scene_model is not None and scene_model.has_masks
        self.has_alpha = scene_model is not None and scene_model.has_alpha
        device_is_cuda = str(self.kwargs.get("device", "cpu")).startswith("cuda")
        implementation = choose_implementation(self.config.implementation, device_is_cuda)

        use_box = self.config.bounds == "plant-box" or (
            self.config.bounds == "auto" and plant_box is not None and (self.has_masks or self.has_alpha)
        )
        if use_box:
            box = plant_box if plant_box is not None else self.scene_box
            normalizer = PositionNormalizer(box.aabb)
            self.collider = AABBBoxCollider(box, near_plane=self.config.near_plane)
        else:
            normalizer = PositionNormalizer(self.scene_box.aabb, spatial_distortion=SceneContraction(order=float("inf")))
            self.collider = NearFarCollider(near_plane=self.config.near_plane, far_plane=self.config.far_plane)
        self.uses_plant_box = use_box

        footprint = scene_model.pixel_footprint if scene_model is not None else None
        max_res = self.config.max_res or self._max_res_from_footprint(footprint, normalizer)
        self.field = PlantField(
            normalizer,
            num_levels=self.config.num_levels,
            min_res=self.config.min_res,
            max_res=max_res,
            log2_hashmap_size=self.config.log2_hashmap_size,
            features_per_level=self.config.features_per_level,
            hidden_dim=self.config.hidden_dim,
            geo_feat_dim=self.config.geo_feat_dim,
            hidden_dim_color=self.config.hidden_dim_color,
            num_layers_color=self.config.num_layers_color,
            sh_levels=self.config.sh_levels,
            footprint_attenuation=self.config.footprint_attenuation,
            implementation=implementation,
        )
        self.finest_resolution = max_res

        num_proposals = len(self.config.num_proposal_samples_per_ray)
        args = self.config.proposal_net_args_list
        self.proposal_networks = torch.nn.ModuleList(
            ProposalDensityField(normalizer, implementation=implementation, **args[min(i, len(args) - 1)])
            for i in range(num_proposals)
        )
        self.density_fns = [network.density_at for network in self.proposal_networks]

        def update_schedule(step: int) -> float:
            n = self.config.proposal_update_every
            return float(np.clip(np.interp(step, [0, self.config.proposal_warmup], [0, n]), 1, n))

        self.proposal_sampler = ProposalNetworkSampler(
            num_nerf_samples_per_ray=self.config.num_nerf_samples_per_ray,
            num_proposal_samples_per_ray=self.config.num_proposal_samples_per_ray,
            num_proposal_network_iterations=num_proposals,
            single_jitter=False,
            update_sched=update_schedule,
            # bounded box: uniform first samples; unbounded: nerfstudio's piecewise (near linear, far disparity)
            initial_sampler=UniformSampler(single_jitter=False) if use_box else None,
        )

        masked_box = use_box and self.has_masks and not self.has_alpha
        self.background_field = DirectionalBackgroundField() if masked_box else None
        self.background_volume: Optional[BackgroundVolume] = None
        if masked_box and self._wants_background_volume():
            box = plant_box if plant_box is not None else self.scene_box
            self.background_volume = self.config.background_volume.setup(
                scene_aabb=self.scene_box.aabb,
                plant_aabb=box.aabb,
                near_plane=self.config.near_plane,
                far_plane=self.config.far_plane,
                proposal_update_every=self.config.proposal_update_every,
                proposal_warmup=self.config.proposal_warmup,
                implementation=implementation,
            )
        self.renderer_rgb = RGBRenderer(background_color=self._background_color())
        self.renderer_accumulation = AccumulationRenderer()
        self.renderer_expected_depth = DepthRenderer(method="expected")
        self.renderer_normals = NormalsRenderer()
        self.normals_shader = NormalsShader()
        CONSOLE.print(describe_active_parts(self, implementation))

    def _wants_background_volume(self) -> bool:
        if self.config.background_model != "auto":
            return self.config.background_model == "volume"
        return self.scene_model is not None and self.scene_model.background == "volume"

    def _background_color(self) -> str:
        if self.background_field is not None:
            return "black"  # the background field is composited by hand; the renderer adds nothing
        if self.has_alpha:
            return "random"
        return "last_sample" if not self.uses_plant_box else self.config.background_color

    def _max_res_from_footprint(self, pixel_footprint: Optional[float], normalizer: PositionNormalizer) -> int:
        """n_max = box side / pixel footprint at the plant: no grid cell finer than what a pixel sees."""
        if pixel_footprint is None or pixel_footprint <= 0 or normalizer.spatial_distortion is not None:
            return min(512, self.config.max_res_cap)
        cells = float(normalizer.box_size) / float(pixel_footprint)
        return int(np.clip(math.ceil(cells), 2 * self.config.min_res, self.config.max_res_cap))

    @property
    def active_losses(self) -> Dict[str, bool]:
        return {
            "rgb": self.config.rgb_loss_mult > 0,
            "silhouette": self.has_masks and self.config.silhouette_loss_mult > 0,
            "density": self.config.density_loss_mult > 0,
            "smoothness": self.config.smoothness_loss_mult > 0,
            "interlevel": self.config.interlevel_loss_mult > 0,
            "distortion": self.config.distortion_loss_mult > 0,
            "sparse_depth": self.scene_model is not None
            and self.scene_model.has_sfm_depth
            and self.config.depth_loss_mult > 0,
        }

    def get_param_groups(self) -> Dict[str, List[Parameter]]:
        groups = {"proposal_networks": list(self.proposal_networks.parameters()), "fields": list(self.field.parameters())}
        if self.background_field is not None:
            groups["fields"] += list(self.background_field.parameters())
        if self.background_volume is not None:
            groups["proposal_networks"] += list(self.background_volume.proposal_network.parameters())
            groups["fields"] += list(self.background_volume.field.parameters())
        return groups

    def get_training_callbacks(self, training_callback_attributes: TrainingCallbackAttributes) -> List[TrainingCallback]:
        def set_anneal(step: int) -> None:
            fraction = np.clip(step / self.config.proposal_weights_anneal_max_num_iters, 0, 1)
            slope = self.config.proposal_weights_anneal_slope
            anneal = slope * fraction / ((slope - 1) * fraction + 1)
            self.proposal_sampler.set_anneal(anneal)
            if self.background_volume is not None:
                self.background_volume.sampler.set_anneal(anneal)

        samplers = [self.proposal_sampler]
        if self.background_volume is not None:
            samplers.append(self.background_volume.sampler)
        callbacks = [
            TrainingCallback([TrainingCallbackLocation.AFTER_TRAIN_ITERATION], sampler.step_cb, 1) for sampler in samplers
        ]
        if self.config.use_proposal_weight_anneal:
            callbacks.insert(0, TrainingCallback([TrainingCallbackLocation.BEFORE_TRAIN_ITERATION], set_anneal, 1))
        return callbacks

    # ----------------------------------------------------------------------------------------------------
    # rendering
    def get_outputs(self, ray_bundle: RayBundle, with_background_volume: bool = True) -> Dict[str, Tensor]:
        """Everything the renderers give; ``with_background_volume=False`` skips the 3D background (a pass that
        needs the plant's depth only, as the SfM-depth term's, then gets the direction-only background's rgb)."""
        ray_samples, weights_list, ray_samples_list = self.proposal_sampler(ray_bundle, density_fns=self.density_fns)
        compute_normals = self.config.predict_normals and not self.training
        field_outputs = self.field(ray_samples)
        density = field_outputs[FieldHeadNames.DENSITY]
        weights = render_weights(density, ray_samples.deltas)
        weights_list.append(weights)
        ray_samples_list.append(ray_samples)

        plant_rgb = torch.sum(weights * field_outputs[FieldHeadNames.RGB], dim=-2)
        accumulation = self.renderer_accumulation(weights)
        tau = optical_depth(density, ray_samples.deltas)
        plant_tau = tau.sum(dim=-2)
        background_outputs: Dict[str, Tensor] = {}
        if with_background_volume and self.background_volume is not None and self.background_field is not None:
            rgb, background_outputs = self.background_volume.composite(ray_bundle, plant_tau, plant_rgb, self.background_field)
        elif self.background_field is not None:
            rgb = plant_rgb + (1.0 - accumulation) * self.background_field(ray_bundle.directions)
        else:
            rgb = self.renderer_rgb(rgb=field_outputs[FieldHeadNames.RGB], weights=weights)
        outputs: Dict[str, Tensor] = {
            "rgb": rgb,
            "plant_rgb": plant_rgb,
            "accumulation": accumulation,
            "total_optical_depth": plant_tau,
            "depth": depth_at_fraction(tau, ray_samples.frustums.starts, ray_samples.frustums.ends,
                                       self.config.surface_depth_fraction),
            "expected_depth": self.renderer_expected_depth(weights=weights, ray_samples=ray_samples),
        }
        if compute_normals:
            outputs["normals"] = self.normals_shader(self._normals_where_opaque(ray_samples, weights, accumulation)).detach()
        if self.training:
            outputs["weights_list"] = weights_list
            outputs["ray_samples_list"] = ray_samples_list
            outputs["field_density"] = density
            outputs["sample_positions"] = ray_samples.frustums.get_positions().detach()
        outputs.update(background_outputs)
        return outputs

    def _normals_where_opaque(
        self, ray_samples: RaySamples, weights: Float[Tensor, "*bs n 1"], accumulation: Float[Tensor, "*bs 1"]
    ) -> Float[Tensor, "*bs 3"]:
        """Rendered normals n = normalize(sum_i w_i (-grad sigma_i)) on the rays with plant accumulation >=
        ``normals_min_accumulation``, zero elsewhere: the autograd pass runs on those rays' samples only."""
        normals = torch.zeros(*accumulation.shape[:-1], 3, dtype=weights.dtype, device=weights.device)
        opaque = accumulation[..., 0] >= self.config.normals_min_accumulation
        if bool(opaque.any()):
            with torch.enable_grad():
                gradients = self.field(ray_samples[opaque], compute_normals=True)[FieldHeadNames.NORMALS]
            normals[opaque] = self.renderer_normals(normals=gradients, weights=weights[opaque].detach()).to(normals)
        return normals

    @nerfstudio_boundary  # under ns-export, the export guard's InputError is one line and exit 2, not a traceback
    def get_rgba_image(self, outputs: Dict[str, Tensor], output_name: str = "rgb") -> Tensor:
        """RGBA of the plant alone: alpha = plant accumulation, so ns-export keeps plant points only; its point-cloud
        loop stops on a nearly empty plant box instead of spinning (:mod:`tomato_nerf.models.export_guard`)."""
        if self.background_field is None:
            rgba = super().get_rgba_image(outputs, output_name)
        else:
            accumulation = outputs["accumulation"]
            rgba = torch.cat([outputs["plant_rgb"] / accumulation.clamp_min(1e-10), accumulation], dim=-1)
        check_point_cloud_export(rgba[..., -1])
        return rgba

    # ----------------------------------------------------------------------------------------------------
    # losses and metrics
    def _prediction_and_target(self, outputs: Dict[str, Tensor], batch: Dict[str, Tensor]) -> Tuple[Tensor, Tensor]:
        image = batch["image"].to(self.device)
        if self.background_field is not None:
            return outputs["rgb"], image[..., :3]
        return self.renderer_rgb.blend_background_for_loss_computation(
            pred_image=outputs["rgb"], pred_accumulation=outputs["accumulation"], gt_image=image
        )

    def get_metrics_dict(self, outputs: Dict[str, Tensor], batch: Dict[str, Tensor]) -> Dict[str, Tensor]:
        pred, target = self._prediction_and_target(outputs, batch)
        mse = torch.mean((pred.detach() - target) ** 2)
        return {"psnr": -10.0 * torch.log10(mse.clamp_min(1e-10))}

    def get_loss_dict(
        self, outputs: Dict[str, Tensor], batch: Dict[str, Tensor], metrics_dict: Optional[Dict[str, Tensor]] = None
    ) -> Dict[str, Tensor]:
        config = self.config
        pixel_weight = batch.get("loss_weight")
        pixel_weight = pixel_weight.to(self.device) if pixel_weight is not None else None
        pred, target = self._prediction_and_target(outputs, batch)
        losses = {"rgb_loss": config.rgb_loss_mult * weighted_mse(pred, target, pixel_weight)}  # eq. (2)
        if not self.training:
            return losses
        active = self.active_losses
        if active["silhouette"] and "mask" in batch:
            mask = batch["mask"].to(self.device).float()
            losses["silhouette_loss"] = config.silhouette_loss_mult * silhouette_loss(  # eq. (3), BCE form
                outputs["total_optical_depth"], mask, pixel_weight
            )
        if active["interlevel"]:
            losses["interlevel_loss"] = config.interlevel_loss_mult * interlevel_loss(
                outputs["weights_list"], outputs["ray_samples_list"]
            )
            if "background_weights_list" in outputs:
                losses["background_interlevel_loss"] = config.interlevel_loss_mult * interlevel_loss(
                    outputs["background_weights_list"], outputs["background_ray_samples_list"]
                )
        if active["distortion"]:
            losses["distortion_loss"] = config.distortion_loss_mult * distortion_loss(
                outputs["weights_list"], outputs["ray_samples_list"]
            )
        positions = outputs["sample_positions"]
        if active["density"]:
            truth = outputs["field_density"]
            losses["density_loss"] = config.density_loss_mult * sum(  # eq. (4)
                density_mse_loss(density_fn(positions), truth) for density_fn in self.density_fns
            ) / len(self.density_fns)
        if active["smoothness"]:
            flat = positions.reshape(-1, 3)
            chosen = flat[torch.randint(0, flat.shape[0], (min(config.smoothness_num_points, flat.shape[0]),), device=flat.device)]
            step = float(self.field.normalizer.box_size) * 0.5 / self.finest_resolution
            losses["smoothness_loss"] = config.smoothness_loss_mult * smoothness_loss(  # eq. (5)
                self.field.density_at, chosen, step
            )
        if active["sparse_depth"] and "sfm_depth_rays" in batch:
            # The SfM depth rays are a batch entry of their own: one more pass, only their expected depth (the plant's;
            # the collider sets near / far first, as Model.forward does).
            depth_rays = self.collider(batch["sfm_depth_rays"])
            depth_outputs = self.get_outputs(depth_rays, with_background_volume=False)
            target = batch["sfm_depth"].to(self.device)
            losses["depth_loss"] = config.depth_loss_mult * sparse_depth_loss(depth_outputs["expected_depth"], target)
        return losses

    def get_image_metrics_and_images(
        self, outputs: Dict[str, Tensor], batch: Dict[str, Tensor]
    ) -> Tuple[Dict[str, float], Dict[str, Tensor]]:
        return rgb_eval_metrics_and_images(self.renderer_rgb, outputs, batch)
