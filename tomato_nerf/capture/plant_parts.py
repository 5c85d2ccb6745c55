"""Which occupied voxels of the target box are the target plant: a plant is what grows from its own base.

Plants in a greenhouse row stand 0.4-0.6 m apart and their leaves touch, so a neighbour can stand inside the box
the cameras orbit. It is then as consistent across the views as the target, and a visual hull keeps it. What tells
them apart is where each stands:

1. *Bases*: the footprint on the ground of the occupied voxels in the lowest ``base_height`` of the box (pots,
   stem feet), cut into 8-connected parts; a part is a base when at least ``min_base_cells`` of its cells, and at
   least ``min_base_share`` of the largest part's, stand on the box's floor (its lowest ``floor_height``): a leaf
   hanging low does not reach the floor, a pot does, and a speck of floor the hull kept is no pot.
2. A base is a plant's only when what it is joined to through occupied voxels (26-connected) rises at least
   ``min_rise`` above the box's floor: a plant grows from it. A blob of floor beside the pot, as large as a small
   pot, has nothing above it.
3. The target's base is the base nearest the orbit's axis.
4. With more than one base, each occupied voxel belongs to the base it is joined to by the shortest path through
   occupied voxels (geodesic distance, 26-connected, metric voxel edges: :class:`skimage.graph.MCP_Geometric`);
   a voxel joined to no base belongs to the base whose centre is nearest across the ground.

One base (a lone plant, or a row on one continuous slab): every occupied voxel is the target's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from jaxtyping import Bool, Float
from scipy import ndimage
from skimage.graph import MCP_Geometric


@dataclass(frozen=True)
class BaseOptions:
    """How the plants' bases are found (lengths in orbit radii)."""

    base_height: float = 0.1
    """Height above the box's floor of the slab whose footprint holds the bases (a pot, a stem's foot)."""
    floor_height: float = 0.03
    """Height above the box's floor of the layer a base must stand on."""
    min_base_cells: int = 6
    """Footprint parts with fewer cells than this on the floor are not bases."""
    min_base_share: float = 0.2
    """Nor are parts with fewer floor cells than this share of the largest part's: a speck of floor the hull kept (a
    half orbit carves less) can stand nearer an arc's fitted axis than the pot and take the plant from it; a pot, the
    target's or a neighbour's, is far larger (benchmarks/results/notes.md, arc180 1008)."""
    min_rise: float = 0.2
    """Height above the box's floor that the voxels joined to a base must reach (twice ``base_height``: a stem
    above the pot): a 59-cell blob of floor beside a pot of 210 floor cells, joined to nothing higher than 0.09,
    took the top leaves the hull had cut from the stem (benchmarks/results/notes.md, down45 1009)."""


def base_parts(
    occupied: Bool[np.ndarray, "x y z"], slab_cells: int, floor_cells: int, min_cells: int, min_share: float = 0.0
) -> tuple:
    """(labels, count): the footprint of ``occupied``'s lowest ``slab_cells`` layers in 8-connected parts with at
    least ``min_cells`` cells, and ``min_share`` of the largest part's, occupied in the lowest ``floor_cells``
    layers, numbered 1..count (0: no base)."""
    footprint = occupied[:, :, : max(1, slab_cells)].any(axis=2)
    on_floor = occupied[:, :, : max(1, floor_cells)].any(axis=2)
    labels, count = ndimage.label(footprint, structure=np.ones((3, 3), dtype=bool))
    sizes = np.bincount(labels.ravel(), weights=on_floor.ravel(), minlength=count + 1)
    sizes[0] = 0.0
    small = sizes < max(min_cells, min_share * sizes.max())
    small[0] = True
    remap = np.cumsum(~small) * ~small
    return remap[labels], int((~small).sum())


def target_voxels(
    occupied: Bool[np.ndarray, "x y z"],
    cell_size: Float[np.ndarray, "3"],
    axis_cell: Float[np.ndarray, "2"],
    orbit_radius: float,
    options: BaseOptions = BaseOptions(),
) -> Bool[np.ndarray, "x y z"]:
    """The occupied voxels that grow from the base nearest the axis (module docstring).

    ``cell_size``: a voxel's edges (SfM units, orbit frame: e1, e2, up); ``axis_cell``: the orbit axis in
    (fractional) cell indices of the first two axes."""
    slab = int(np.ceil(options.base_height * orbit_radius / cell_size[2]))
    floor = int(np.ceil(options.floor_height * orbit_radius / cell_size[2]))
    bases, count = base_parts(occupied, slab, floor, options.min_base_cells, options.min_base_share)
    if count <= 1:
        return occupied.copy()
    costs = np.where(occupied, 1.0, np.inf)
    layers = np.arange(occupied.shape[2]) < max(1, slab)
    rise_cells = options.min_rise * orbit_radius / cell_size[2]
    distances, kept_bases = [], []
    for k in range(1, count + 1):
        starts = np.argwhere((bases == k)[:, :, None] & occupied & layers)
        distance = MCP_Geometric(costs, sampling=tuple(cell_size), fully_connected=True).find_costs(starts)[0]
        if np.nonzero(np.isfinite(distance).any(axis=(0, 1)))[0].max() + 1 >= rise_cells:
            distances.append(distance)
            kept_bases.append(k)
    if len(kept_bases) <= 1:
        return occupied.copy()
    cells = np.stack(np.nonzero(bases), axis=1)
    labels = bases[bases > 0]
    centres = np.stack([cells[labels == k].mean(axis=0) for k in kept_bases])  # cell units
    across = (centres - axis_cell) * cell_size[:2]
    target = int(np.argmin(np.linalg.norm(across, axis=1)))
    distance = np.stack(distances)
    owner = np.argmin(distance, axis=0)
    lone = occupied & ~np.isfinite(distance.min(axis=0))
    if lone.any():
        where = np.stack(np.nonzero(lone), axis=1)[:, :2]
        across_ground = np.linalg.norm((where[:, None, :] - centres[None]) * cell_size[:2], axis=2)
        owner[lone] = np.argmin(across_ground, axis=1)
    return occupied & (owner == target)
