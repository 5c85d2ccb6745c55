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


def _plant(centres: np.ndarray, x: float, canopy: float = 0.33, pot_radius: float = 0.1) -> np.ndarray:
    """A pot (0.2 high) on the floor at (x, 0), a stem up to 0.7 and a round canopy round (x, 0, 0.7)."""
    across = np.hypot(centres[..., 0] - x, centres[..., 1])
    pot = (across <= pot_radius) & (centres[..., 2] <= 0.2)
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


def test_a_speck_of_floor_nearer_the_axis_than_an_off_axis_pot_is_no_base():
    """A 180-degree arc: its fitted axis misses the pot by a tenth of the radius, and the less carved hull keeps a
    patch of floor nearer that axis; the patch must not take the plant (it did: 26 floor cells against 887)."""
    centres = _centres()
    plant = _plant(centres, 0.2, pot_radius=0.18)  # 100 floor cells; the speck 8
    speck = (np.hypot(centres[..., 0] + 0.09, centres[..., 1]) <= 0.05) & (centres[..., 2] <= 0.03)
    hanging_leaf = (np.hypot(centres[..., 0] + 0.09, centres[..., 1]) <= 0.03) & (centres[..., 2] >= 0.03) \
        & (centres[..., 2] <= 0.7)  # down from the crown onto the speck: the plant rises from it too
    occupied = plant | speck | hanging_leaf
    kept = target_voxels(occupied, CELL, AXIS_CELL, orbit_radius=1.0)
    assert kept[plant].all()
    lone = target_voxels(occupied, CELL, AXIS_CELL, orbit_radius=1.0, options=BaseOptions(min_base_share=0.0))
    assert lone[plant].mean() < 0.5 and not lone[plant & (centres[..., 2] <= 0.2)].any()  # without the share the
    # speck is the target's base and the pot a neighbour's: the bug this names


def test_a_blob_of_floor_nothing_grows_from_is_no_base():
    """Looking down 45 degrees the hull kept a blob of floor beside the pot (a fifth of its floor cells) and cut the
    top leaves off the stem; the leaves nearer the blob across the ground went to it, and hid the target (down45
    1009: IoU 0.85 / 0.75, 0.94 / 0.91 without the blob)."""
    centres = _centres()
    plant = _plant(centres, 0.0)
    blob = (np.hypot(centres[..., 0], centres[..., 1] + 0.2) <= 0.05) & (centres[..., 2] <= 0.06)
    leaf = np.linalg.norm(centres - np.array([0.0, -0.45, 0.75]), axis=-1) <= 0.06  # joined to nothing
    occupied = plant | blob | leaf
    kept = target_voxels(occupied, CELL, AXIS_CELL, orbit_radius=1.0)
    assert kept[plant].all() and kept[leaf].all()
    grown_from_anything = target_voxels(occupied, CELL, AXIS_CELL, orbit_radius=1.0, options=BaseOptions(min_rise=0.0))
    assert not grown_from_anything[leaf].any()  # without the rise the blob takes the leaf: the bug this names
