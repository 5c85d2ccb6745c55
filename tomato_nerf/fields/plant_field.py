"""The plant field (paper Fig. 4-5): hash grid over the plant box -> density MLP; SH(view) -> colour MLP.

Also the proposal density field (paper III.B): the same hash grid idea, smaller, density only.

Positions are normalised to [0, 1]^3 either by the tight plant box (scenes with masks) or, for scenes
without masks, by nerfstudio's L-inf scene contraction of the whole scene box (mapped from [-2, 2]).
Samples outside [0, 1]^3 get zero density: the box is the model's support.
"""

from __future__ import annotations

from typing import Dict, Literal, Optional, Tuple

import torch
from jaxtyping import Float
from torch import Tensor, nn

from nerfstudio.cameras.rays import RaySamples
from nerfstudio.data.scene_box import SceneBox
from nerfstudio.field_components.encodings import HashEncoding, SHEncoding
from nerfstudio.field_components.field_heads import FieldHeadNames
from nerfstudio.field_components.mlp import MLP
from nerfstudio.field_components.spatial_distortions import SpatialDistortion
from nerfstudio.fields.base_field import Field, get_normalized_directions

from tomato_nerf.field_components.hash_encoding import CPUHashEncoding, check_finite_positions, level_resolutions

MAX_LOG_DENSITY = 15.0
"""sigma = exp(min(raw, 15)): up to 3.3e6 per unit length, never inf (paper's density head, clamped)."""

try:  # pragma: no cover - depends on the machine
    import tinycudann  # noqa: F401

    TCNN_AVAILABLE = True
except Exception:  # ImportError, or a CUDA error at import on a CPU-only machine
    TCNN_AVAILABLE = False


def choose_implementation(requested: Literal["auto", "tcnn", "torch"], device_is_cuda: bool) -> str:
    """tcnn where tiny-cuda-nn exists and the model runs on CUDA, our CPU hash grid otherwise."""
    if requested == "auto":
        return "tcnn" if (TCNN_AVAILABLE and device_is_cuda) else "torch"
    return requested


def make_hash_encoding(
    implementation: str, num_levels: int, min_res: int, max_res: int, log2_hashmap_size: int, features_per_level: int
) -> nn.Module:
    """nerfstudio's tcnn HashEncoding on CUDA, :class:`CPUHashEncoding` otherwise (faster than nerfstudio's torch path)."""
    if implementation == "tcnn":
        return HashEncoding(num_levels, min_res, max_res, log2_hashmap_size, features_per_level, implementation="tcnn")
    return CPUHashEncoding(num_levels, min_res, max_res, log2_hashmap_size, features_per_level)


def density_from_raw(raw: Tensor) -> Tensor:
    """sigma = exp(raw) with raw clamped at MAX_LOG_DENSITY so sigma stays finite.

    Computed in float32 even under float16 autocast: exp(15) = 3.3e6 overflows float16 (max 65504).
    """
    return torch.exp(raw.float().clamp(max=MAX_LOG_DENSITY))


def footprint_level_weights(
    footprint_radius: Float[Tensor, "*bs 1"], resolutions: Float[Tensor, "levels"]
) -> Float[Tensor, "*bs levels"]:
    """Zip-NeRF's feature down-weighting: w_l = erf(1 / sqrt(8 r^2 n_l^2)).

    r is the sample's footprint radius in the grid's normalised units and n_l the level's resolution:
    levels whose cells are much finer than the footprint (r n_l >> 1) fade out, so a coarse view cannot
    write blur into fine levels.
    """
    return torch.erf(1.0 / (torch.sqrt(torch.tensor(8.0)) * footprint_radius.clamp_min(1e-12) * resolutions))


class PositionNormalizer(nn.Module):
    """World position -> [0, 1]^3 grid coordinates, by the plant box or by scene contraction."""

    def __init__(self, aabb: Float[Tensor, "2 3"], spatial_distortion: Optional[SpatialDistortion] = None) -> None:
        super().__init__()
        self.register_buffer("aabb", aabb.clone())
        self.spatial_distortion = spatial_distortion

    @property
    def box_size(self) -> Tensor:
        """Side of the cube the grid spans, in world units (4 for the contracted [-2, 2] space)."""
        return (self.aabb[1] - self.aabb[0]).max() if self.spatial_distortion is None else torch.tensor(4.0)

    def forward(self, positions: Float[Tensor, "*bs 3"]) -> Tuple[Float[Tensor, "*bs 3"], Float[Tensor, "*bs"]]:
        check_finite_positions(positions, "PositionNormalizer (sample positions entering the field)")
        if self.spatial_distortion is not None:
            unit = (self.spatial_distortion(positions) + 2.0) / 4.0
        else:
            unit = SceneBox.get_normalized_positions(positions, self.aabb)
        inside = ((unit >= 0.0) & (unit <= 1.0)).all(dim=-1)
        return unit.clamp(0.0, 1.0), inside


class PlantField(Field):
    """sigma(x), c(x, d) of the plant (paper Fig. 5).

    Args:
        normalizer: maps world positions into the grid's unit cube.
        num_levels, min_res, max_res, log2_hashmap_size, features_per_level: the hash grid (L, T, F).
        hidden_dim: width of the one-hidden-layer density MLP.
        geo_feat_dim: features passed from the density MLP to the colour MLP.
        hidden_dim_color, num_layers_color: the colour MLP.
        sh_levels: spherical-harmonic degree + 1 of the view-direction encoding.
        footprint_attenuation: fade hash levels finer than a sample's footprint (needs ray pixel areas).
    """

    def __init__(
        self,
        normalizer: PositionNormalizer,
        num_levels: int = 12,
        min_res: int = 16,
        max_res: int = 512,
        log2_hashmap_size: int = 17,
        features_per_level: int = 2,
        hidden_dim: int = 64,
        geo_feat_dim: int = 15,
        hidden_dim_color: int = 64,
        num_layers_color: int = 2,
        sh_levels: int = 4,
        footprint_attenuation: bool = False,
        implementation: str = "torch",
    ) -> None:
        super().__init__()
        self.normalizer = normalizer
        self.geo_feat_dim = geo_feat_dim
        self.footprint_attenuation = footprint_attenuation
        self._track_positions = False
        self.num_levels = num_levels
        self.features_per_level = features_per_level
        self.register_buffer("level_resolutions", level_resolutions(num_levels, min_res, max_res), persistent=False)
        self.encoding = make_hash_encoding(
            implementation, num_levels, min_res, max_res, log2_hashmap_size, features_per_level
        )
        self.density_mlp = MLP(
            in_dim=num_levels * features_per_level,
            num_layers=1,
            layer_width=hidden_dim,
            out_dim=1 + geo_feat_dim,
            activation=nn.ReLU(),
            implementation=implementation,
        )
        self.direction_encoding = SHEncoding(levels=sh_levels, implementation=implementation)
        self.color_mlp = MLP(
            in_dim=self.direction_encoding.get_out_dim() + geo_feat_dim,
            num_layers=num_layers_color,
            layer_width=hidden_dim_color,
            out_dim=3,
            activation=nn.ReLU(),
            out_activation=nn.Sigmoid(),
            implementation=implementation,
        )

    def encode(
        self, positions: Float[Tensor, "*bs 3"], footprint_radius: Optional[Float[Tensor, "*bs 1"]] = None
    ) -> Tuple[Float[Tensor, "*bs features"], Float[Tensor, "*bs"]]:
        """Hash features of world positions (attenuated by footprint when enabled) and the in-box mask."""
        unit, inside = self.normalizer(positions)
        features = self.encoding(unit.reshape(-1, 3)).reshape(*unit.shape[:-1], -1).to(unit.dtype)
        if self.footprint_attenuation and footprint_radius is not None:
            radius = footprint_radius / self.normalizer.box_size.to(footprint_radius)
            weights = footprint_level_weights(radius, self.level_resolutions)
            features = (
                features.view(*features.shape[:-1], self.num_levels, self.features_per_level) * weights[..., None]
            ).flatten(-2)
        return features, inside

    def density_at(self, positions: Float[Tensor, "*bs 3"]) -> Float[Tensor, "*bs 1"]:
        """sigma at bare positions (no footprint): for losses and for ns-export's density queries."""
        features, inside = self.encode(positions)
        raw = self.density_mlp(features)[..., :1]
        return density_from_raw(raw) * inside[..., None]

    def forward(self, ray_samples: RaySamples, compute_normals: bool = False) -> Dict[FieldHeadNames, Tensor]:
        self._track_positions = compute_normals
        return super().forward(ray_samples, compute_normals=compute_normals)

    def get_density(self, ray_samples: RaySamples) -> Tuple[Tensor, Tensor]:
        positions = ray_samples.frustums.get_positions()
        if self._track_positions and not positions.requires_grad:
            positions.requires_grad_(True)  # normals = -grad sigma, only when asked (costly in training)
        self._sample_locations = positions
        footprint = None
        if self.footprint_attenuation and ray_samples.frustums.pixel_area is not None:
            distance = 0.5 * (ray_samples.frustums.starts + ray_samples.frustums.ends)
            footprint = distance * torch.sqrt(ray_samples.frustums.pixel_area / torch.pi)
        features, inside = self.encode(positions, footprint)
        hidden = self.density_mlp(features)
        raw, geo_features = hidden[..., :1], hidden[..., 1:]
        self._density_before_activation = raw
        return density_from_raw(raw) * inside[..., None], geo_features

    def get_outputs(
        self, ray_samples: RaySamples, density_embedding: Optional[Tensor] = None
    ) -> Dict[FieldHeadNames, Tensor]:
        assert density_embedding is not None
        directions = get_normalized_directions(ray_samples.frustums.directions)
        encoded_directions = self.direction_encoding(directions.reshape(-1, 3)).reshape(*directions.shape[:-1], -1)
        rgb = self.color_mlp(torch.cat([encoded_directions.to(density_embedding), density_embedding], dim=-1))
        return {FieldHeadNames.RGB: rgb.to(directions)}


class ProposalDensityField(Field):
    """Cheap density-only hash-MLP for the proposal sampler (paper III.B, Mip-NeRF 360's proposal nets)."""

    def __init__(
        self,
        normalizer: PositionNormalizer,
        num_levels: int = 5,
        min_res: int = 16,
        max_res: int = 128,
        log2_hashmap_size: int = 16,
        features_per_level: int = 2,
        hidden_dim: int = 16,
        implementation: str = "torch",
    ) -> None:
        super().__init__()
        self.normalizer = normalizer
        self.encoding = make_hash_encoding(
            implementation, num_levels, min_res, max_res, log2_hashmap_size, features_per_level
        )
        self.mlp = MLP(
            in_dim=num_levels * features_per_level,
            num_layers=1,
            layer_width=hidden_dim,
            out_dim=1,
            activation=nn.ReLU(),
            implementation=implementation,
        )

    def density_at(self, positions: Float[Tensor, "*bs 3"]) -> Float[Tensor, "*bs 1"]:
        unit, inside = self.normalizer(positions)
        features = self.encoding(unit.reshape(-1, 3)).reshape(*unit.shape[:-1], -1).to(unit.dtype)
        return density_from_raw(self.mlp(features)) * inside[..., None]

    def get_density(self, ray_samples: RaySamples) -> Tuple[Tensor, None]:
        return self.density_at(ray_samples.frustums.get_positions()), None

    def get_outputs(self, ray_samples: RaySamples, density_embedding: Optional[Tensor] = None) -> dict:
        return {}
