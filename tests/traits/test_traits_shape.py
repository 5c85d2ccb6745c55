"""Fruit by shape: curvature from normals (against a per-point loop), round-surface masks, caps, the green floor."""

from __future__ import annotations

import numpy as np
import pytest

from tomato_nerf.traits.curvature import principal_curvatures
from tomato_nerf.traits.segmentation import round_surface_mask


def _sphere(centre, radius, n, rng, keep=None):
    """Points and outward normals on a sphere; ``keep(unit_vectors)`` selects the directions kept."""
    unit = rng.normal(size=(n, 3))
    unit /= np.linalg.norm(unit, axis=1, keepdims=True)
    if keep is not None:
        unit = unit[keep(unit)]
    return np.asarray(centre) + radius * unit, unit


def _curvatures_by_loop(points, normals, neighbours):
    """Reference: per point, the symmetric 2 x 2 K with dn_t = K dp_t by np.linalg.lstsq, eigenvalues sorted."""
    from scipy.spatial import cKDTree

    _, index = cKDTree(points).query(points, k=neighbours + 1)
    out = []
    for i in range(len(points)):
        n = normals[i]
        u = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
        rows, rhs = [], []
        for j in index[i, 1:]:
            dp, dn = points[j] - points[i], normals[j] - normals[i]
            a, b = np.array([dp @ u, dp @ v]), np.array([dn @ u, dn @ v])
            rows += [[a[0], a[1], 0.0], [0.0, a[0], a[1]]]
            rhs += [b[0], b[1]]
        e, f, g = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)[0]
        out.append(np.sort(np.linalg.eigvalsh([[e, f], [f, g]]))[::-1])
    return np.array(out)


def test_principal_curvatures_of_known_shapes_and_against_a_loop():
    rng = np.random.default_rng(0)
    points, normals = _sphere([0.0, 0.0, 0.0], 0.02, 3000, rng)
    k1, k2 = principal_curvatures(points, normals)
    assert np.allclose(k1, 50.0, rtol=1e-6) and np.allclose(k2, 50.0, rtol=1e-6)  # 1 / r
    angle, height = rng.uniform(0, 2 * np.pi, 3000), rng.uniform(0, 0.1, 3000)
    radial = np.stack([np.cos(angle), np.sin(angle), np.zeros(3000)], axis=1)
    k1, k2 = principal_curvatures(radial * 0.005 + np.outer(height, [0, 0, 1]), radial)
    assert np.allclose(k1, 200.0, rtol=1e-6) and np.allclose(k2, 0.0, atol=1e-6)  # a stem: curved one way
    flat = np.stack([rng.uniform(0, 0.1, 2000), rng.uniform(0, 0.1, 2000), np.zeros(2000)], axis=1)
    k1, k2 = principal_curvatures(flat, np.tile([0.0, 0.0, 1.0], (2000, 1)))
    assert np.allclose(k1, 0.0, atol=1e-9) and np.allclose(k2, 0.0, atol=1e-9)
    # an ellipsoid with noisy normals: the vectorised fit is the loop's
    unit = rng.normal(size=(400, 3))
    unit /= np.linalg.norm(unit, axis=1, keepdims=True)
    axes = np.array([0.03, 0.02, 0.015])
    points = unit * axes
    normals = points / axes**2
    normals = normals / np.linalg.norm(normals, axis=1, keepdims=True) + rng.normal(scale=0.05, size=(400, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    k1, k2 = principal_curvatures(points, normals, neighbours=12)
    reference = _curvatures_by_loop(points, normals, 12)
    assert np.allclose(k1, reference[:, 0], rtol=1e-6, atol=1e-6) and np.allclose(k2, reference[:, 1], rtol=1e-6, atol=1e-6)
    in_chunks = principal_curvatures(points, normals, neighbours=12, chunk=37)  # memory-bounded: same numbers
    assert np.array_equal(in_chunks[0], k1) and np.array_equal(in_chunks[1], k2)


def test_only_surfaces_curved_alike_both_ways_within_fruit_sizes_are_round():
    k1 = np.array([50.0, 50.0, 200.0, 0.0, 500.0, 5.0, -50.0])
    k2 = np.array([50.0, 20.0, 0.0, 0.0, 500.0, 5.0, -50.0])
    # sphere r 20 mm, mildly elongated, stem, plane, 2 mm ball (too small), 20 cm ball (too big), concave
    round_ = round_surface_mask(k1, k2, smallest_radius=0.005, largest_radius=0.08)
    assert round_.tolist() == [True, True, False, False, False, False, False]
    assert not round_surface_mask(np.array([np.nan]), np.array([np.nan]), 0.005, 0.08).any()


def test_a_fruit_lit_in_separate_patches_is_found_from_its_caps():
    """A 60 mm fruit whose fruit-coloured points come in three separate patches (caps of 45 degrees around three
    horizontal directions, 16 mm apart): no patch surrounds its axis, so without the caps' pass nothing is found;
    with it, the fruit is."""
    from dataclasses import replace

    from tomato_nerf.traits import fruit
    from tomato_nerf.traits.options import FruitFinderOptions

    rng = np.random.default_rng(3)
    lights = np.array([[np.cos(a), np.sin(a), 0.0] for a in np.radians([0.0, 120.0, 240.0])])
    lit = lambda unit: (unit @ lights.T).max(axis=1) > np.cos(np.radians(45.0))
    points, _ = _sphere([0.0, 0.0, 0.5], 0.03, 12000, rng, keep=lit)
    spacing = fruit.neighbour_spacing(points)
    found = fruit.find_fruit(points, spacing, plant_height=0.9)
    assert len(found) == 1
    assert abs(found[0].spheroid.equatorial_radius - 0.03) < 1e-3 and np.linalg.norm(found[0].spheroid.centre - [0, 0, 0.5]) < 1e-3
    no_caps = replace(FruitFinderOptions(), cap_reach=0.0)
    assert fruit.find_fruit(points, spacing, plant_height=0.9, options=no_caps) == []


def test_green_fruit_floor_follows_the_ripe_fruit_of_the_plant():
    from tomato_nerf.traits.measure import green_fruit_floor
    from tomato_nerf.traits.options import GreenFruitOptions
    from tomato_nerf.traits.spheroid import Spheroid

    green = GreenFruitOptions()
    ripe = [Spheroid(np.zeros(3), r, r, 0.0) for r in (0.030, 0.035, 0.040)]
    assert green_fruit_floor(ripe, metric=True) == pytest.approx(green.of_ripe * 0.070)
    assert green_fruit_floor(ripe, metric=False) == pytest.approx(green.of_ripe * 0.070)  # a ratio: no metres needed
    assert green_fruit_floor(ripe[:1], metric=True) == green.min_diameter_m  # one ripe fruit says too little
    assert green_fruit_floor([], metric=False) == 0.0


def test_a_green_candidate_needs_support_or_a_tight_fit_and_a_whole_one_may_be_smaller():
    """Ripe median 70 mm: a 50 mm green sphere (0.71 of it) passes only when it carries half a whole fruit's points;
    a thinly covered one passes only with a tight fit (a leaf's curl fits loosely)."""
    from tomato_nerf.traits.measure import green_fruit_kept
    from tomato_nerf.traits.options import GreenFruitOptions
    from tomato_nerf.traits.spheroid import Spheroid

    o = GreenFruitOptions()
    assert o.of_ripe_well_supported < 50 / 70 < o.of_ripe
    ripe = [Spheroid(np.zeros(3), r, r, 0.0) for r in (0.030, 0.035, 0.040)]
    small = Spheroid(np.zeros(3), 0.025, 0.025, 0.02 * 0.025)
    assert green_fruit_kept(small, o.well_supported, ripe, metric=True)
    assert not green_fruit_kept(small, o.well_supported - 0.01, ripe, metric=True)
    tight = Spheroid(np.zeros(3), 0.035, 0.035, 0.5 * o.loose_fit * 0.035)
    loose = Spheroid(np.zeros(3), 0.035, 0.035, 1.5 * o.loose_fit * 0.035)
    thin = 0.5 * o.min_support
    assert green_fruit_kept(tight, thin, ripe, metric=True) and not green_fruit_kept(loose, thin, ripe, metric=True)
    assert green_fruit_kept(loose, o.min_support, ripe, metric=True)


def test_a_green_fruit_as_dark_as_the_leaves_is_found_by_its_shape():
    """Leaves (flat discs), a stem, two red fruit and a green fruit of the leaves' own colour: with the cloud's
    normals the green fruit is found by its round surface and no leaf is; without normals it is not found."""
    from tomato_nerf.traits.frame import SceneFrame, Units
    from tomato_nerf.traits.measure import measure_traits

    rng = np.random.default_rng(5)
    leaf_green, red = [0.2, 0.42, 0.12], [0.8, 0.1, 0.05]
    parts = []
    stem = np.stack([rng.normal(0, 0.002, 3000), rng.normal(0, 0.002, 3000), rng.uniform(0, 0.8, 3000)], axis=1)
    stem_normals = np.c_[stem[:, :2], np.zeros(3000)]
    parts.append((stem, stem_normals / np.linalg.norm(stem_normals, axis=1, keepdims=True), leaf_green))
    for k in range(12):  # leaves: discs of 6 cm, tilted
        centre = np.array([0.15 * np.cos(k), 0.15 * np.sin(k), 0.1 + 0.05 * k])
        normal = np.array([0.3 * np.cos(2 * k), 0.3 * np.sin(2 * k), 1.0])
        normal /= np.linalg.norm(normal)
        u = np.cross(normal, [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(normal, u)
        radius, angle = 0.03 * np.sqrt(rng.uniform(0, 1, 1500)), rng.uniform(0, 2 * np.pi, 1500)
        disc = centre + (radius * np.cos(angle))[:, None] * u + (radius * np.sin(angle))[:, None] * v
        parts.append((disc, np.tile(normal, (1500, 1)), leaf_green))
    for centre in ([0.1, 0.0, 0.3], [-0.1, 0.05, 0.35]):
        parts.append((*_sphere(centre, 0.012, 1500, rng), red))
    parts.append((*_sphere([0.0, -0.12, 0.5], 0.012, 1500, rng), leaf_green))
    points = np.concatenate([p for p, _, _ in parts])
    normals = np.concatenate([n for _, n, _ in parts])
    colours = np.concatenate([np.tile(c, (len(p), 1)) for p, _, c in parts])
    scene = SceneFrame(np.array([0.0, 0.0, 1.0]), "test", Units(1.0, 0.0, "test"))
    with_shape = measure_traits(points, colours, scene, normals=normals)
    assert sorted(f.colour_class for f in with_shape.fruit) == ["green", "ripening", "ripening"]
    green = next(f for f in with_shape.fruit if f.colour_class == "green")
    assert np.linalg.norm(green.spheroid.centre[:2] - [0.0, -0.12]) < 2e-3
    assert abs(green.spheroid.equatorial_radius - 0.012) < 1e-3
    without = measure_traits(points, colours, scene)
    assert sorted(f.colour_class for f in without.fruit) == ["ripening", "ripening"]
