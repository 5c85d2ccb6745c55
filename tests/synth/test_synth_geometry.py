"""Primitives, culling, the procedural plant: exact intersections, sampling, bounds, kinds."""

from __future__ import annotations

import numpy as np
import pytest

from tomato_nerf.synth.cameras import fit_orbit_radius, look_at, PinholeCamera
from tomato_nerf.synth.plant import KINDS, PART_FRUIT, build_plant
from tomato_nerf.synth.raycast import PinholeGrid, cast

PLANT = build_plant("tomato", seed=2)


@pytest.mark.parametrize("name", ["fruit", "stalks", "leaflets", "pot", "soil"])
def test_rays_along_normals_hit_sampled_points(name):
    """A ray shot back along the normal from 5 cm off a sampled point hits that primitive at t = 5 cm."""
    group = PLANT.groups()[name]
    rng = np.random.default_rng(0)
    index = rng.integers(0, group.n, size=400)
    points, normals = group.sample(index, rng)
    normals = np.broadcast_to(normals, points.shape)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9)
    for side in (1.0, -1.0) if group.two_sided else (1.0,):
        origins = points + side * 0.05 * normals
        t = group.intersect(index, origins, -side * normals)
        np.testing.assert_allclose(t, 0.05, atol=1e-7)
    # Rays pointing away from the surface (outward, from the point itself) miss solids entirely.
    if group.solid:
        t = group.intersect(index, points + 1e-4 * normals, normals)
        assert np.all(np.isinf(t))


def test_solids_inside_and_areas():
    fruit = PLANT.fruit
    rng = np.random.default_rng(1)
    centre_inside = fruit.inside(0, fruit.centers[:1])
    surface, n = fruit.sample(np.zeros(100, dtype=int), rng)
    assert centre_inside.all() and not fruit.inside(0, surface + 1e-4 * n).any() and fruit.inside(0, surface - 1e-4 * n).all()
    r = 0.03
    sphere_area = 4 * np.pi * r * r
    from tomato_nerf.synth.primitives import Capsules, Ellipsoids

    np.testing.assert_allclose(Ellipsoids(np.zeros((1, 3)), np.full((1, 3), r)).areas(), sphere_area, rtol=1e-6)
    cap = Capsules(np.zeros((1, 3)), np.array([[0, 0, 0.1]]), np.array([r]))
    np.testing.assert_allclose(cap.areas(), 2 * np.pi * r * 0.1 + sphere_area)


def test_culling_rectangles_contain_every_projected_surface_point():
    cam = PinholeCamera(48, 48, 50.0, 50.0, 24.0, 24.0, look_at(np.array([0.9, -0.4, 0.6]), np.array([0.0, 0.0, 0.4])))
    for name, group in PLANT.groups().items():
        centres, radii = group.bounding_spheres()
        r0, r1, c0, c1 = cam.sphere_rects(centres, radii, supersample=3)
        index = np.repeat(np.arange(group.n), 50)
        points, _ = group.sample(index, np.random.default_rng(3))
        u, v, z = cam.project(points)
        col, row = np.floor(u * 3).astype(int), np.floor(v * 3).astype(int)  # sub-pixel grid cells
        seen = (z > 0) & (col >= 0) & (col < 144) & (row >= 0) & (row < 144)
        i = index[seen]
        assert np.all((row[seen] >= r0[i]) & (row[seen] < r1[i]) & (col[seen] >= c0[i]) & (col[seen] < c1[i])), name


def test_ray_caster_matches_brute_force():
    """Culled z-buffer == nearest hit over all primitives for every ray."""
    cam = PinholeCamera(24, 24, 26.0, 26.0, 12.0, 12.0, look_at(np.array([1.0, 0.3, 0.7]), np.array([0.0, 0.0, 0.45])))
    grid = PinholeGrid(cam, 1)
    groups = list(PLANT.groups().values())
    hits = cast(groups, grid, budget=5000)  # small batches exercise the batching
    dirs = grid.directions.reshape(-1, 3)
    best = np.full(len(dirs), np.inf)
    for g in groups:
        for i in range(g.n):
            best = np.minimum(best, g.intersect(np.full(len(dirs), i), cam.position, dirs))
    np.testing.assert_array_equal(hits.t.reshape(-1), best)
    assert np.isfinite(best).mean() > 0.1


def test_orbit_radius_keeps_points_in_frame():
    points = PLANT.fruit.centers
    centre = points.mean(axis=0)
    radius = fit_orbit_radius(points, centre, 40.0, 15.0, fill=0.8)
    limit = 0.8 * np.tan(np.radians(20.0))
    worst = 0.0
    for az in np.linspace(0, 2 * np.pi, 72, endpoint=False):
        pos = centre + np.array([radius * np.cos(az), radius * np.sin(az), radius * np.tan(np.radians(15.0))])
        c2w = look_at(pos, centre)
        cam = (points - pos) @ c2w[:3, :3]
        worst = max(worst, float(np.max(np.abs(cam[:, :2]) / -cam[:, 2:])))
    assert worst <= limit + 1e-9 and worst > limit * 0.98  # tight: the worst point touches the limit


@pytest.mark.parametrize("kind", ["tomato", "cherry"])
def test_kind_sets_fruit_count_and_size(kind):
    params = KINDS[kind]
    for seed in range(4):
        plant = build_plant(kind, seed)
        n = plant.fruit.n
        assert params.fruit_count[0] <= n <= params.fruit_count[1]
        radii = plant.fruit.radii[:, 0]
        assert np.all((radii >= params.fruit_radius[0]) & (radii <= params.fruit_radius[1]))
        assert {f.ripeness for f in plant.fruit_info} == {"red", "orange", "green"}
        lo, hi = plant.aabb()
        assert 0.5 <= hi[2] <= 1.0 and lo[2] == 0.0
        assert np.all(plant.attrs["fruit"]["part"] == PART_FRUIT)


def test_kinds_differ_and_plants_follow_the_seed():
    tomato, cherry = build_plant("tomato", 0), build_plant("cherry", 0)
    assert cherry.fruit.n > 2 * tomato.fruit.n
    assert tomato.fruit.radii[:, 0].min() > 2 * cherry.fruit.radii[:, 0].max()
    again = build_plant("tomato", 0)
    np.testing.assert_array_equal(again.leaflets.centers, tomato.leaflets.centers)
    assert not np.array_equal(build_plant("tomato", 1).stalks.a[:5], tomato.stalks.a[:5])


def test_fruit_do_not_overlap_each_other_or_the_pot():
    for kind in ("tomato", "cherry"):
        plant = build_plant(kind, 1)
        c, r = plant.fruit.centers, plant.fruit.radii[:, 0]
        d = np.linalg.norm(c[:, None] - c[None], axis=2) + np.eye(len(c))
        assert np.all(d >= (r[:, None] + r[None]) * (1 - np.eye(len(c)))), kind
        low = c[:, 2] - plant.fruit.radii[:, 2] < plant.pot.height[0]
        assert np.all(np.linalg.norm(c[low, :2], axis=1) > plant.pot.r_top[0] + r[low])


def test_stem_top_makes_a_seedling_or_a_tall_plant_and_leaves_the_default_alone():
    """A 0.3 m seedling has leaves only; a 1.8 m plant has more leaves and trusses; the kind's own plant does
    not change when no height is asked for."""
    default, same = build_plant("tomato", 7), build_plant("tomato", 7, None)
    seedling, tall = build_plant("tomato", 7, 0.3), build_plant("tomato", 7, 1.8)
    assert np.array_equal(default.leaflets.centers, same.leaflets.centers)
    assert seedling.fruit.n == 0 and 0.28 < seedling.aabb()[1][2] < 0.4
    assert 1.75 < tall.aabb()[1][2] < 1.95
    assert len(tall.leaflets.centers) > 2 * len(default.leaflets.centers) > 4 * len(seedling.leaflets.centers)
    assert len(tall.fruit_info) > len(default.fruit_info)
    with pytest.raises(ValueError, match="stem"):
        build_plant("tomato", 7, 0.2)
