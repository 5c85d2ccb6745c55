"""A cheap 3D background around the plant box, for scenes whose background is near (floor, walls, neighbours).

The plant keeps its own tight box, sampler and field; this component samples the whole ray
[near, far] in nerfstudio's L-inf scene contraction with one small proposal network and a few samples
of a low-resolution :class:`~tomato_nerf.fields.plant_field.PlantField` (nerfacto's recipe, scaled down),
with zero density inside the plant box so the two fields never overlap. The model composites the plant
as one slab among these samples (:func:`~tomato_nerf.model_components.rendering.composite_plant_in_background`).
The silhouette loss never sees this field: it constrains the plant's opacity only.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable, Dict, List, NamedTuple, Tuple, Type

import numpy as np
import torch
from jaxtyping import Bool, Float
from torch import Tensor, nn

from nerfstudio.cameras.rays import RayBundle, RaySamples
from nerfstudio.configs.base_config import InstantiateConfig
from nerfstudio.field_components.field_heads import FieldHeadNames
from nerfstudio.field_components.spatial_distortions import SceneContraction
from nerfstudio.model_components.ray_samplers import ProposalNetworkSampler
from nerfstudio.model_components.renderers import DepthRenderer

from tomato_nerf.fields.plant_field import PlantField, PositionNormalizer, ProposalDensityField
from tomato_nerf.model_components.rendering import composite_plant_in_background, optical_depth, render_weights


class BackgroundSamples(NamedTuple):
    """What the background volume gives the model for one batch of rays."""

    ray_samples: RaySamples
    density: Float[Tensor, "*bs num_samples 1"]
    rgb: Float[Tensor, "*bs num_samples 3"]
    weights_list: List[Tensor]
    """The proposal network's weights (the last entry, the field's own, is appended by the model)."""
    ray_samples_list: List[RaySamples]


def outside_box(positions: Float[Tensor, "*bs 3"], aabb: Float[Tensor, "2 3"]) -> Bool[Tensor, "*bs 1"]:
    """True where a position is not inside the (closed) box."""
    inside = ((positions >= aabb[0]) & (positions <= aabb[1])).all(dim=-1, keepdim=True)
    return ~inside


@dataclass
class BackgroundVolumeConfig(InstantiateConfig):
    """Size of the 3D background (a nerfacto scaled down: it only has to be sharp at the background's distance)."""

    _target: Type = field(default_factory=lambda: BackgroundVolume)
    num_levels: int = 8
    """Hash levels over the contracted cube [-2, 2]^3."""
    max_res: int = 256
    """Finest hash resolution over that cube."""
    log2_hashmap_size: int = 17
    """log2 of the per-level table size."""
    hidden_dim: int = 32
    """Width of the density and colour MLPs."""
    num_proposal_samples: int = 48
    """Proposal samples per ray."""
    num_samples: int = 12
    """Field samples per ray."""
    proposal_args: Dict = field(
        default_factory=lambda: {"num_levels": 5, "max_res": 96, "log2_hashmap_size": 20, "hidden_dim": 16}
    )
    """The proposal density field (all levels dense at res <= 96: cheap on a CPU)."""


class BackgroundVolume(nn.Module):
    """Proposal sampler + small contracted field for everything outside the plant box (module docstring)."""

    def __init__(
        self,
        config: BackgroundVolumeConfig,
        scene_aabb: Float[Tensor, "2 3"],
        plant_aabb: Float[Tensor, "2 3"],
        near_plane: float,
        far_plane: float,
        proposal_update_every: int,
        proposal_warmup: int,
        implementation: str,
    ) -> None:
        super().__init__()
        self.config = config
        normalizer = PositionNormalizer(scene_aabb, spatial_distortion=SceneContraction(order=float("inf")))
        self.register_buffer("plant_aabb", plant_aabb.clone().float())
        self.near_plane = near_plane
        self.far_plane = far_plane
        self.field = PlantField(
            normalizer,
            num_levels=config.num_levels,
            max_res=config.max_res,
            log2_hashmap_size=config.log2_hashmap_size,
            hidden_dim=config.hidden_dim,
            geo_feat_dim=7,
            hidden_dim_color=config.hidden_dim,
            num_layers_color=1,
            sh_levels=2,
            footprint_attenuation=False,
            implementation=implementation,
        )
        self.proposal_network = ProposalDensityField(normalizer, implementation=implementation, **config.proposal_args)

        def update_schedule(step: int) -> float:
            return float(np.clip(np.interp(step, [0, proposal_warmup], [0, proposal_update_every]), 1, proposal_update_every))

        self.sampler = ProposalNetworkSampler(
            num_nerf_samples_per_ray=config.num_samples,
            num_proposal_samples_per_ray=(config.num_proposal_samples,),
            num_proposal_network_iterations=1,
            single_jitter=False,
            update_sched=update_schedule,
        )
        self.density_fns: List[Callable[[Tensor], Tensor]] = [self._proposal_density]
        self.depth_renderer = DepthRenderer(method="median")

    def _proposal_density(self, positions: Float[Tensor, "*bs 3"]) -> Float[Tensor, "*bs 1"]:
        return self.proposal_network.density_at(positions) * outside_box(positions, self.plant_aabb)

    def forward(self, ray_bundle: RayBundle) -> BackgroundSamples:
        """Samples of the whole ray [near_plane, far_plane] (the plant box's own near / far are left alone)."""
        whole_ray = dataclasses.replace(
            ray_bundle,
            nears=torch.full_like(ray_bundle.origins[..., :1], self.near_plane),
            fars=torch.full_like(ray_bundle.origins[..., :1], self.far_plane),
        )
        ray_samples, weights_list, ray_samples_list = self.sampler(whole_ray, density_fns=self.density_fns)
        outputs = self.field(ray_samples)
        positions = ray_samples.frustums.get_positions()
        density = outputs[FieldHeadNames.DENSITY] * outside_box(positions, self.plant_aabb)
        return BackgroundSamples(ray_samples, density, outputs[FieldHeadNames.RGB], weights_list, ray_samples_list)

    def composite(
        self,
        ray_bundle: RayBundle,
        plant_tau: Float[Tensor, "*bs 1"],
        plant_rgb: Float[Tensor, "*bs 3"],
        beyond: Callable[[Tensor], Tensor],
    ) -> Tuple[Float[Tensor, "*bs 3"], Dict[str, object]]:
        """rgb of the plant slab among this volume's samples, plus ``beyond(directions)`` (the sky) times the light
        left; with the background's own weights / samples for its interlevel loss (training) or its depth (eval).
        ``ray_bundle.nears`` is where each ray enters the plant box (the plant's collider set it)."""
        samples = self(ray_bundle)
        tau = optical_depth(samples.density, samples.ray_samples.deltas)
        middle = 0.5 * (samples.ray_samples.frustums.starts + samples.ray_samples.frustums.ends)
        behind = middle > ray_bundle.nears[..., None, :]
        rgb, _, plant_transmittance, residual = composite_plant_in_background(tau, samples.rgb, behind, plant_tau, plant_rgb)
        rgb = rgb + residual * beyond(ray_bundle.directions)
        own_weights = render_weights(samples.density, samples.ray_samples.deltas)  # the background alone
        outputs: Dict[str, object] = {"plant_transmittance": plant_transmittance}
        if self.training:
            outputs["background_weights_list"] = samples.weights_list + [own_weights]
            outputs["background_ray_samples_list"] = samples.ray_samples_list + [samples.ray_samples]
        else:
            outputs["background_depth"] = self.depth_renderer(weights=own_weights, ray_samples=samples.ray_samples)
        return rgb, outputs
