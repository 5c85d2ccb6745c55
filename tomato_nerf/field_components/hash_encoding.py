"""Multiresolution hash encoding (Instant-NGP, paper section III.A) built for the CPU.

Level l has resolution n_l = floor(n_min * b^l), b = exp((ln n_max - ln n_min) / (L - 1)). A point
x in [0, 1]^3 is encoded per level as the trilinear blend of the F-dim features at the 8 vertices of
its cell:  f_l(x) = sum_c w_c(x) * table[index_l(c)], w_c = prod_k (t_k if c_k else 1 - t_k).

index_l is 1:1 (dense) when the level's (n_l + 1)^3 vertices fit in T entries, as in Instant-NGP, and the
spatial hash  (c_x * 1) xor (c_y * 2654435761) xor (c_z * 805459861) mod T  otherwise.

CPU speed: the 8 corners x L levels are looked up by ONE ``index_select`` (whose backward is one
``index_add_``) and blended by one weighted sum, instead of 8 gathers and 7 lerps per level as in
nerfstudio's torch HashEncoding (``embedding_bag`` was measured slower: its backward sorts). ``level_weights`` lets a caller attenuate levels finer than a
sample's footprint (Zip-NeRF's anti-aliasing idea) without recomputing anything.
"""

from __future__ import annotations

import math
from typing import Optional

import torch
from jaxtyping import Float
from torch import Tensor, nn

_PRIMES = (1, 2654435761, 805459861)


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
        dense = vertices <= self.hash_table_size
        sizes = torch.where(dense, vertices, torch.full_like(vertices, self.hash_table_size))
        offsets = torch.cat([torch.zeros(1, dtype=torch.int64), torch.cumsum(sizes, 0)[:-1]])
        self.register_buffer("resolutions", resolutions, persistent=False)
        self.register_buffer("dense", dense, persistent=False)
        self.register_buffer("offsets", offsets, persistent=False)
        self.table = nn.Parameter((torch.rand(int(sizes.sum()), features_per_level) * 2 - 1) * init_scale)

    def get_out_dim(self) -> int:
        return self.num_levels * self.features_per_level

    def corner_indices_and_weights(
        self, positions: Float[Tensor, "n 3"]
    ) -> tuple[Tensor, Float[Tensor, "n levels 8"]]:
        """Table rows of the 8 cell vertices at every level and their trilinear weights.

        Built per axis on [n, L, 2] tensors and combined by broadcasting into [n, L, 2, 2, 2], so the
        big [n, L, 8] tensors are touched by only two integer ops and one product.
        """
        scaled = positions[:, None, :] * self.resolutions[None, :, None]  # [n, L, 3]
        cell = torch.floor(scaled).clamp_min(0)
        cell = torch.minimum(cell, (self.resolutions - 1).clamp_min(0)[None, :, None])  # x = 1 stays in the last cell
        frac = scaled - cell  # gradients flow through here (normals)
        low = cell.long()
        axis_vertices = torch.stack([low, low + 1], dim=-1)  # [n, L, 3, 2]
        axis_weights = torch.stack([1 - frac, frac], dim=-1)  # [n, L, 3, 2]
        weights = (
            axis_weights[:, :, 2, :, None, None]
            * axis_weights[:, :, 1, None, :, None]
            * axis_weights[:, :, 0, None, None, :]
        ).reshape(*frac.shape[:2], 8)  # corner order c_x + 2 c_y + 4 c_z
        num_dense = int(self.dense.sum())
        parts = []
        if num_dense:
            v = axis_vertices[:, :num_dense]
            side = (self.resolutions[:num_dense].long() + 1)[None, :, None]
            x, y, z = v[:, :, 0], v[:, :, 1] * side, v[:, :, 2] * side * side
            parts.append(z[..., :, None, None] + y[..., None, :, None] + x[..., None, None, :])
        if num_dense < self.num_levels:
            v = axis_vertices[:, num_dense:]
            x, y, z = v[:, :, 0] * _PRIMES[0], v[:, :, 1] * _PRIMES[1], v[:, :, 2] * _PRIMES[2]
            hashed = z[..., :, None, None] ^ y[..., None, :, None] ^ x[..., None, None, :]
            parts.append(hashed % self.hash_table_size)
        index = torch.cat(parts, dim=1).reshape(*frac.shape[:2], 8) + self.offsets[None, :, None]
        return index, weights

    def forward(
        self, positions: Float[Tensor, "*bs 3"], level_weights: Optional[Float[Tensor, "*bs levels"]] = None
    ) -> Float[Tensor, "*bs features"]:
        batch_shape = positions.shape[:-1]
        flat = positions.reshape(-1, 3).float()
        index, weights = self.corner_indices_and_weights(flat)
        if level_weights is not None:
            weights = weights * level_weights.reshape(-1, self.num_levels, 1).to(weights.dtype)
        # index_select's backward is a plain index_add_ (no sort), the fastest scatter on the CPU
        corner_features = self.table.index_select(0, index.reshape(-1)).view(*index.shape, self.features_per_level)
        features = (corner_features * weights[..., None]).sum(dim=-2)
        return features.reshape(*batch_shape, self.num_levels * self.features_per_level)
