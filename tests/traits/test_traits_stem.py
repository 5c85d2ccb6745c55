"""The plant's structure from its cloud (`traits.stem.plant_structure`): stem, nodes, leaf lengths and areas."""

from __future__ import annotations

import numpy as np
import pytest

from tomato_nerf.traits.stem import plant_structure, sheet_area

RNG = np.random.default_rng(0)
SPACING = 0.003  # the cloud's point spacing (m)


def _cylinder(base: np.ndarray, top: np.ndarray, radius: float) -> np.ndarray:
    axis = top - base
    length = float(np.linalg.norm(axis))
    count = int(2 * np.pi * radius * length / SPACING**2) + 50
    u = axis / length
    e1 = np.cross(u, [1.0, 0.0, 0.0] if abs(u[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    t, a = RNG.uniform(0, length, count), RNG.uniform(0, 2 * np.pi, count)
    return base + t[:, None] * u + radius * (np.cos(a)[:, None] * e1 + np.sin(a)[:, None] * e2)


def _rectangle(corner: np.ndarray, along: np.ndarray, across: np.ndarray) -> np.ndarray:
    count = int(np.linalg.norm(along) * np.linalg.norm(across) / SPACING**2)
    s, t = RNG.uniform(0, 1, count), RNG.uniform(0, 1, count)
    return corner + s[:, None] * along + t[:, None] * across


def _disc(centre: np.ndarray, radius: float) -> np.ndarray:
    count = int(np.pi * radius**2 / SPACING**2)
    r, a = radius * np.sqrt(RNG.uniform(0, 1, count)), RNG.uniform(0, 2 * np.pi, count)
    return centre + np.stack([r * np.cos(a), r * np.sin(a), np.zeros(count)], axis=1)


NODES = (0.30, 0.42, 0.55, 0.70)
PETIOLE, BLADE, BLADE_WIDTH = 0.08, 0.20, 0.10


def _plant() -> np.ndarray:
    """A pot (0.15 m), a 6 mm stem to 0.9 m, four leaves: a petiole rising at 30 degrees, a flat blade beyond."""
    parts = [_cylinder(np.zeros(3), np.array([0.0, 0.0, 0.15]), 0.1), _disc(np.array([0.0, 0.0, 0.15]), 0.1),
             _cylinder(np.array([0.0, 0.0, 0.15]), np.array([0.0, 0.0, 0.9]), 0.006)]
    for k, z in enumerate(NODES):
        azimuth = np.radians(137.5 * k)
        out = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
        rise = np.cos(np.radians(30)) * out + np.array([0.0, 0.0, np.sin(np.radians(30))])
        start, end = np.array([0.0, 0.0, z]) + 0.006 * out, np.array([0.0, 0.0, z]) + PETIOLE * rise
        parts.append(_cylinder(start, end, 0.002))
        side = np.cross([0.0, 0.0, 1.0], out)
        parts.append(_rectangle(end - 0.5 * BLADE_WIDTH * side, BLADE * out, BLADE_WIDTH * side))
    return np.concatenate(parts)


def test_four_leaves_on_a_stem_their_nodes_lengths_and_areas():
    structure = plant_structure(_plant())
    assert structure is not None
    leaves = structure.leaves
    assert len(leaves) == len(NODES)
    np.testing.assert_allclose([leaf.node_height for leaf in leaves], NODES, atol=0.02)
    np.testing.assert_allclose([leaf.length for leaf in leaves], PETIOLE + BLADE, rtol=0.1)
    np.testing.assert_allclose([leaf.area for leaf in leaves], BLADE * BLADE_WIDTH, rtol=0.15)
    np.testing.assert_allclose(structure.internodes, np.diff(NODES), atol=0.02)
    assert structure.stem_length == pytest.approx(0.75, rel=0.05)
    assert structure.stem_diameter == pytest.approx(0.012, rel=0.15)


@pytest.mark.parametrize("tilt_deg", [0.0, 40.0, 45.0, 90.0])
def test_a_sheets_area_does_not_depend_on_how_it_lies_on_the_grid(tilt_deg):
    tilt = np.radians(tilt_deg)
    along, across = np.array([0.2, 0.0, 0.0]), np.array([0.0, 0.1 * np.cos(tilt), 0.1 * np.sin(tilt)])
    assert sheet_area(_rectangle(np.zeros(3), along, across)) == pytest.approx(0.02, rel=0.1)


def test_a_cloud_without_a_stem_gives_none():
    blob = RNG.normal(scale=0.2, size=(5000, 3)) + np.array([0.0, 0.0, 0.5])
    assert plant_structure(blob) is None


def test_a_grown_synthetic_plants_stem_nodes_and_leaves_from_its_true_surface():
    """The plant of `synth --age 30` (seed 5), its surface sampled: a first stage, before trained clouds."""
    from tomato_nerf.synth.growth import grown_plant
    from tomato_nerf.synth.surface_points import sample_surface
    from tomato_nerf.synth.truth import structure_truth

    plant = grown_plant("tomato", 5, 30.0)
    truth = structure_truth(plant)
    cloud = sample_surface(plant, 100_000, 5)
    structure = plant_structure(cloud.points, [f.center for f in plant.fruit_info], [f.radii[0] for f in plant.fruit_info])
    assert structure.stem_length == pytest.approx(truth["main_stem_length"], rel=0.06)
    assert abs(len([leaf for leaf in structure.leaves if leaf.length >= 0.1]) - truth["leaf_count_long"]) <= 2
    true_nodes = np.array([leaf["node_height"] for leaf in truth["leaves"]])
    gaps = [np.abs(true_nodes - leaf.node_height).min() for leaf in structure.leaves]
    assert np.mean(np.array(gaps) <= 0.03) >= 0.8, gaps
    matched = [(leaf.length, truth["leaves"][int(np.argmin(np.abs(true_nodes - leaf.node_height)))]["length"])
               for leaf in structure.leaves]
    assert np.median([abs(m - t) / t for m, t in matched]) <= 0.15, matched
    assert sum(leaf.area for leaf in structure.leaves) == pytest.approx(truth["leaf_area"], rel=0.3)
