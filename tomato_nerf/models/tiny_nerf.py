"""tiny-nerf: the small NeRF of the citrus mini-NeRF study, as a nerfstudio Model.

Positional encoding with L bands, a D x W ReLU MLP with a NeRF skip, no view direction, sigmoid RGB,
ReLU/softplus density, N stratified uniform samples per ray between near and far, no hierarchical
sampling (study section 3.2; volume rendering eqs. (2)-(4)).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Literal, Optional, Tuple, Type

import torch
from torch import Tensor
from torch.nn import Parameter

from nerfstudio.cameras.rays import RayBundle
from nerfstudio.field_components.field_heads import FieldHeadNames
from nerfstudio.model_components.ray_samplers import UniformSampler
from nerfstudio.model_components.renderers import AccumulationRenderer, DepthRenderer, RGBRenderer
from nerfstudio.model_components.scene_colliders import AABBBoxCollider, NearFarCollider
from nerfstudio.models.base_model import Model, ModelConfig

from tomato_nerf.fields.tiny_field import TinyNeRFField
from tomato_nerf.model_components.rendering import render_weights
from tomato_nerf.models.evaluation import rgb_eval_metrics_and_images


@dataclass
class TinyNeRFModelConfig(ModelConfig):
    """tiny-nerf: the flags below are the knobs of the citrus study's experiments."""

    _target: Type = field(default_factory=lambda: TinyNeRFModel)
    num_layers: int = 8
    """D: hidden layers of the MLP (study: 8 vs 16)."""
    layer_width: int = 256
    """W: channels per hidden layer."""
    num_frequencies: int = 6
    """L: positional-encoding frequency bands per axis (study: 6 vs 24)."""
    num_samples: int = 64
    """N: stratified uniform samples per ray (study: 55 vs 65)."""
    skip_connections: Tuple[int, ...] = (4,)
    """Layers that see the encoded input again (NeRF's skip)."""
    density_activation: Literal["relu", "softplus"] = "softplus"
    """Density output: softplus (default) or ReLU as in NeRF. The hidden layers are ReLU either way (study). With
    a ReLU output the freshly initialised 8 x 256 MLP gives sigma = 0 on every sample for 6 of 9 seeds (ns-train's
    seed 42 among them): no gradient reaches the weights and the model renders the background forever."""
    bounds: Literal["scene-box", "near-far"] = "scene-box"
    """Where samples go: between the ray's entry and exit of the scene box, or fixed near/far planes."""
    near_plane: float = 0.05
    """Near plane (also the minimum distance with scene-box bounds)."""
    far_plane: float = 6.0
    """Far plane, used with near-far bounds."""
    background_color: Literal["random", "black", "white"] = "random"
    """Background behind the samples; random trains RGBA scenes' alpha (and lets ns-export filter by it)."""


class TinyNeRFModel(Model):
    """Uniform samples -> TinyNeRFField -> volume rendering."""

    config: TinyNeRFModelConfig

    def populate_modules(self) -> None:
        # The base class would build a near/far collider from collider_params; ours is chosen by `bounds`.
        if self.config.bounds == "scene-box":
            self.collider = AABBBoxCollider(self.scene_box, near_plane=self.config.near_plane)
        else:
            self.collider = NearFarCollider(near_plane=self.config.near_plane, far_plane=self.config.far_plane)
        self.field = TinyNeRFField(
            aabb=self.scene_box.aabb,
            num_frequencies=self.config.num_frequencies,
            num_layers=self.config.num_layers,
            layer_width=self.config.layer_width,
            skip_connections=self.config.skip_connections,
            density_activation=self.config.density_activation,
        )
        self.sampler = UniformSampler(num_samples=self.config.num_samples, train_stratified=True)
        self.renderer_rgb = RGBRenderer(background_color=self.config.background_color)
        self.renderer_accumulation = AccumulationRenderer()
        self.renderer_depth = DepthRenderer(method="median")
        self.renderer_expected_depth = DepthRenderer(method="expected")

    def get_param_groups(self) -> Dict[str, List[Parameter]]:
        return {"fields": list(self.field.parameters())}

    def get_outputs(self, ray_bundle: RayBundle) -> Dict[str, Tensor]:
        ray_samples = self.sampler(ray_bundle)
        field_outputs = self.field(ray_samples)
        weights = render_weights(field_outputs[FieldHeadNames.DENSITY], ray_samples.deltas)
        return {
            "rgb": self.renderer_rgb(rgb=field_outputs[FieldHeadNames.RGB], weights=weights),
            "accumulation": self.renderer_accumulation(weights),
            "depth": self.renderer_depth(weights, ray_samples),
            "expected_depth": self.renderer_expected_depth(weights, ray_samples),
        }

    def get_metrics_dict(self, outputs: Dict[str, Tensor], batch: Dict[str, Tensor]) -> Dict[str, Tensor]:
        pred, gt = self.renderer_rgb.blend_background_for_loss_computation(
            pred_image=outputs["rgb"], pred_accumulation=outputs["accumulation"], gt_image=batch["image"].to(self.device)
        )
        return {"psnr": -10.0 * torch.log10(torch.mean((pred.detach() - gt) ** 2).clamp_min(1e-10))}

    def get_loss_dict(
        self, outputs: Dict[str, Tensor], batch: Dict[str, Tensor], metrics_dict: Optional[Dict[str, Tensor]] = None
    ) -> Dict[str, Tensor]:
        pred, gt = self.renderer_rgb.blend_background_for_loss_computation(
            pred_image=outputs["rgb"], pred_accumulation=outputs["accumulation"], gt_image=batch["image"].to(self.device)
        )
        return {"rgb_loss": torch.mean((pred - gt) ** 2)}

    def get_image_metrics_and_images(
        self, outputs: Dict[str, Tensor], batch: Dict[str, Tensor]
    ) -> Tuple[Dict[str, float], Dict[str, Tensor]]:
        return rgb_eval_metrics_and_images(self.renderer_rgb, outputs, batch)
