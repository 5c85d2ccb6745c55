"""Multiresolution hash encoding (Instant-NGP, paper section III.A) built for the CPU.

Level l has resolution n_l = floor(n_min * b^l), b = exp((ln n_max - ln n_min) / (L - 1)). A point
x in [0, 1]^3 is encoded per level as the trilinear blend of the F-dim features at the 8 vertices of
its cell:  f_l(x) = sum_c w_c(x) * table[index_l(c)], w_c = prod_k (t_k if c_k else 1 - t_k).

index_l is 1:1 (dense) when the level's (n_l + 1)^3 vertices fit in T entries, as in Instant-NGP, and the
spatial hash  (c_x * 1) xor (c_y * 2654435761) xor (c_z * 805459861) mod T  otherwise.

CPU speed: dense levels are stored as 3D feature volumes and interpolated by ``grid_sample`` (one
fused C++ kernel per level, forward and backward); the hashed levels' 8 corners x levels are looked up
by ONE ``index_select`` (whose backward is one ``index_add_``) and blended by one batched matrix
product, instead of 8 gathers and 7 lerps per level as in nerfstudio's torch HashEncoding
(``embedding_bag`` was measured slower: its backward sorts). ``level_weights`` lets a caller attenuate levels finer than a
sample's footprint (Zip-NeRF's anti-aliasing idea) without recomputing anything.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from jaxtyping import Float
from torch import Tensor, nn

_PRIMES = (1, 2654435761, 805459861)


def check_finite_positions(positions: Tensor, where: str) -> None:
    """Raise ValueError when any coordinate is NaN or infinite: a NaN position would silently make every
    feature, density and gradient NaN downstream (grid_sample and the hash index have no NaN semantics)."""
    finite = torch.isfinite(positions)
    if not bool(finite.all()):
        bad = (~finite).reshape(-1, positions.shape[-1]).any(dim=-1)
        first = positions.reshape(-1, positions.shape[-1])[bad][0].tolist()
        raise ValueError(
            f"{where}: {int(bad.sum())} of {bad.numel()} positions are NaN or infinite (first: {first}); "
            "positions must be finite -- check the camera poses and the near/far planes"
        )


def level_resolutions(num_levels: int, min_res: int, max_res: int) -> Tensor:
    """n_l = floor(n_min * b^l) with the growth factor b spanning [min_res, max_res] (Instant-NGP eq. 2-3)."""
    if num_levels == 1:
        return torch.tensor([float(min_res)])
    growth = math.exp((math.log(max_res) - math.log(min_res)) / (num_levels - 1))
    return torch.floor(min_res * growth ** torch.arange(num_levels, dtype=torch.float64)).float()


class CPUHashEncoding(nn.Module):
    """Hash-grid encoding of positions in [0, 1]^3 to L * F features (see module docstring).

    Args:
        num_levels: L.
        min_res: coarsest resolution n_min.
        max_res: finest resolution n_max.
        log2_hashmap_size: log2 of the per-level table size T.
        features_per_level: F.
        init_scale: features start uniform in [-init_scale, init_scale].
    """

    def __init__(
        self,
        num_levels: int = 16,
        min_res: int = 16,
        max_res: int = 1024,
        log2_hashmap_size: int = 19,
        features_per_level: int = 2,
        init_scale: float = 1e-4,
    ) -> None:
        super().__init__()
        self.num_levels = num_levels
        self.features_per_level = features_per_level
        self.hash_table_size = 2**log2_hashmap_size
        resolutions = level_resolutions(num_levels, min_res, max_res)
        vertices = (resolutions.long() + 1) ** 3
        self.num_dense = int((vertices <= self.hash_table_size).sum())  # resolutions grow: dense levels come first
        hashed_resolutions = resolutions[self.num_dense :]
        self.register_buffer("resolutions", resolutions, persistent=False)
        self.register_buffer("hashed_resolutions", hashed_resolutions, persistent=False)
        offsets = torch.arange(len(hashed_resolutions), dtype=torch.int64) * self.hash_table_size
        self.register_buffer("offsets", offsets, persistent=False)
        # dense level l: a [1, F, n+1, n+1, n+1] volume indexed [z, y, x], vertex i at x = i / n
        self.dense_grids = nn.ParameterList(
            nn.Parameter((torch.rand(1, features_per_level, side, side, side) * 2 - 1) * init_scale)
            for side in (resolutions[: self.num_dense].long() + 1).tolist()
        )
        self.table = nn.Parameter(
            (torch.rand(len(hashed_resolutions) * self.hash_table_size, features_per_level) * 2 - 1) * init_scale
        )

    def get_out_dim(self) -> int:
        return self.num_levels * self.features_per_level

    def corner_indices_and_weights(
        self, positions: Float[Tensor, "n 3"]
    ) -> tuple[Tensor, Float[Tensor, "n levels 8"]]:
        """Table rows of the 8 cell vertices at every hashed level and their trilinear weights.

        Built per axis on [n, L, 2] tensors and combined by broadcasting into [n, L, 2, 2, 2], so the
        big [n, L, 8] tensors are touched by only two integer ops and one product.
        """
        resolutions = self.hashed_resolutions
        scaled = positions[:, None, :] * resolutions[None, :, None]  # [n, L, 3]
        cell = torch.minimum(torch.floor(scaled).clamp_min(0), (resolutions - 1)[None, :, None])  # x=1: last cell
        frac = scaled - cell  # gradients flow through here (normals)
        low = cell.long()
        axis_vertices = torch.stack([low, low + 1], dim=-1)  # [n, L, 3, 2]
        axis_weights = torch.stack([1 - frac, frac], dim=-1)  # [n, L, 3, 2]
        weights = (
            axis_weights[:, :, 2, :, None, None]
            * axis_weights[:, :, 1, None, :, None]
            * axis_weights[:, :, 0, None, None, :]
        ).reshape(*frac.shape[:2], 8)  # corner order c_x + 2 c_y + 4 c_z
        x = axis_vertices[:, :, 0] * _PRIMES[0]
        y = axis_vertices[:, :, 1] * _PRIMES[1]
        z = axis_vertices[:, :, 2] * _PRIMES[2]
        hashed = (z[..., :, None, None] ^ y[..., None, :, None] ^ x[..., None, None, :]) % self.hash_table_size
        return hashed.reshape(*frac.shape[:2], 8) + self.offsets[None, :, None], weights

    def dense_features(self, positions: Float[Tensor, "n 3"]) -> list[Float[Tensor, "n F"]]:
        """Trilinear features of every dense level (grid_sample, align_corners: -1 -> vertex 0, 1 -> vertex n)."""
        grid = (positions * 2.0 - 1.0).view(1, -1, 1, 1, 3)
        return [
            F.grid_sample(volume, grid, mode="bilinear", padding_mode="border", align_corners=True)
            .view(self.features_per_level, -1)
            .t()
            for volume in self.dense_grids
        ]

    def hashed_features(self, positions: Float[Tensor, "n 3"]) -> Float[Tensor, "n hashed_levels_x_F"]:
        index, weights = self.corner_indices_and_weights(positions)
        # index_select's backward is a plain index_add_ (no sort), the fastest scatter on the CPU
        corners = self.table.index_select(0, index.reshape(-1)).view(-1, 8, self.features_per_level)
        blended = torch.bmm(weights.reshape(-1, 1, 8), corners)  # [n * L, 1, F]
        return blended.view(positions.shape[0], -1)

    def forward(self, positions: Float[Tensor, "*bs 3"]) -> Float[Tensor, "*bs features"]:
        """Features of positions in [0, 1]^3; outside it, those of the nearest point of the cube.

        The clamp makes the hashed levels agree with the dense levels' ``border`` padding (instead of
        extrapolating the trilinear weights, which grow as |x|^3 and overflow to inf far outside).
        NaN / inf positions raise ValueError.
        """
        check_finite_positions(positions, "CPUHashEncoding")
        batch_shape = positions.shape[:-1]
        flat = positions.reshape(-1, 3).float().clamp(0.0, 1.0)
        parts = self.dense_features(flat)
        if len(self.hashed_resolutions):
            parts.append(self.hashed_features(flat))
        features = parts[0] if len(parts) == 1 else torch.cat(parts, dim=-1)
        return features.reshape(*batch_shape, self.num_levels * self.features_per_level)
