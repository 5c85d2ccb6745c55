"""Which of the hull's voxels are the target plant (`plant_parts.target_voxels`): what grows from the base on the axis."""

from __future__ import annotations

import numpy as np

from tomato_nerf.capture.plant_parts import BaseOptions, target_voxels

N = 64
LOW, HIGH = np.array([-1.0, -1.0, 0.0]), np.array([1.0, 1.0, 1.2])
CELL = (HIGH - LOW) / N
AXIS_CELL = -LOW[:2] / CELL[:2] - 0.5


def _centres() -> np.ndarray:
    axes = [LOW[k] + CELL[k] * (np.arange(N) + 0.5) for k in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)


def _plant(centres: np.ndarray, x: float, canopy: float = 0.33) -> np.ndarray:
    """A pot (radius 0.1, 0.2 high) on the floor at (x, 0), a stem up to 0.7 and a round canopy round (x, 0, 0.7)."""
    across = np.hypot(centres[..., 0] - x, centres[..., 1])
    pot = (across <= 0.1) & (centres[..., 2] <= 0.2)
    stem = (across <= 0.03) & (centres[..., 2] <= 0.7)
    crown = np.linalg.norm(centres - np.array([x, 0.0, 0.7]), axis=-1) <= canopy
    return pot | stem | crown


def test_a_neighbour_standing_in_the_box_is_cut_off_the_target_and_a_low_leaf_stays():
    centres = _centres()
    target, neighbour = _plant(centres, 0.0), _plant(centres, 0.6)  # canopies overlap by 6 cm
    # a leaf of the target hanging to 6 cm above the floor, joined to the crown by its petiole
    hanging = (np.linalg.norm(centres - np.array([-0.3, 0.0, 0.1]), axis=-1) <= 0.06)
    petiole = (np.abs(centres[..., 0] + 0.3) <= 0.03) & (np.abs(centres[..., 1]) <= 0.03) & (centres[..., 2] >= 0.1) \
        & (centres[..., 2] <= 0.5)
    target |= hanging | petiole
    occupied = target | neighbour
    kept = target_voxels(occupied, CELL, AXIS_CELL, orbit_radius=1.0, options=BaseOptions())
    near_half = centres[..., 0] < 0.25  # the target's side of the gap between the stems
    assert kept[target & near_half].mean() >= 0.99
    assert kept[hanging].all()  # it hangs low but stands on no floor: not a base of its own
    far_half = centres[..., 0] > 0.35
    assert kept[neighbour & far_half].mean() <= 0.01
    assert not kept[neighbour & (centres[..., 2] <= 0.2)].any()  # the neighbour's pot


def test_a_lone_plant_keeps_every_voxel():
    centres = _centres()
    occupied = _plant(centres, 0.05)
    kept = target_voxels(occupied, CELL, AXIS_CELL, orbit_radius=1.0)
    assert np.array_equal(kept, occupied)
