"""The small pieces against slow, obvious references: spheroid fit, USDA stages, up axis, trusses."""

from __future__ import annotations

import numpy as np
import pytest

from tomato_nerf.errors import InputError
from tomato_nerf.traits.frame import orbit_up, rotation_to_z
from tomato_nerf.traits.ripeness import USDA_STAGES, lab_of, median_hue, usda_stage
from tomato_nerf.traits.spheroid import fit_spheroid
from tomato_nerf.traits.trusses import assign_trusses


def _spheroid_points(centre, a, c, n, rng, max_polar_deg=180.0):
    """Points on a spheroid, the cap within (180 - max_polar_deg) of the top pole left out (a calyx)."""
    polar = np.arccos(rng.uniform(np.cos(np.radians(max_polar_deg)), np.cos(np.radians(35.0)), n))
    azimuth = rng.uniform(0, 2 * np.pi, n)
    unit = np.stack([np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)], axis=1)
    return np.asarray(centre) + unit * np.array([a, a, c])


def test_spheroid_fit_recovers_a_fruit_without_its_calyx_cap():
    rng = np.random.default_rng(0)
    points = _spheroid_points([0.1, -0.2, 0.5], 0.031, 0.026, 800, rng)
    points += rng.normal(scale=0.0003, size=points.shape)  # 0.3 mm noise
    fit = fit_spheroid(points)
    assert np.linalg.norm(fit.centre - [0.1, -0.2, 0.5]) < 5e-4
    assert abs(fit.equatorial_radius - 0.031) < 4e-4 and abs(fit.polar_radius - 0.026) < 6e-4
    # the same fit in millimetres: the result scales with the unit
    in_mm = fit_spheroid(points * 1000.0)
    assert abs(in_mm.equatorial_radius - 1000 * fit.equatorial_radius) < 1e-3 * in_mm.equatorial_radius


@pytest.mark.parametrize("seed", range(4))
def test_a_flat_patch_is_not_a_spheroid(seed):
    """An exactly flat 50 x 30 mm patch has no spheroid through it; with 0.3 mm noise the algebraic fit is a disc
    (aspect under 0.1, far outside any fruit's 0.6-1.35), whatever the noise made of it."""
    rng = np.random.default_rng(seed)
    patch = np.stack([rng.uniform(0, 0.05, 500), rng.uniform(0, 0.03, 500), np.zeros(500)], axis=1)
    assert fit_spheroid(patch) is None
    noisy = fit_spheroid(patch + rng.normal(scale=0.0003, size=patch.shape), robust=False)
    assert noisy is not None and noisy.polar_radius / noisy.equatorial_radius < 0.1


@pytest.mark.parametrize(
    "rgb, stage",
    [((0.80, 0.11, 0.06), "red"), ((0.90, 0.42, 0.10), "light red"), ((0.92, 0.56, 0.12), "pink"),
     ((0.80, 0.62, 0.12), "turning"), ((0.70, 0.66, 0.15), "breakers"), ((0.46, 0.66, 0.20), "green")],
)
def test_usda_stage_of_colours(rgb, stage):
    assert usda_stage(median_hue(np.array([rgb] * 5))) == stage


def test_stages_go_from_green_to_red_as_the_hue_falls():
    hues = np.linspace(130, 20, 200)
    indices = [USDA_STAGES.index(usda_stage(h)) for h in hues]
    assert indices == sorted(indices) and set(indices) == set(range(len(USDA_STAGES)))
    # brightness does not change the hue: a fruit in shade has the same stage
    lit = np.array([[0.80, 0.40, 0.10]])
    linear = np.where(lit > 0.04045, ((lit + 0.055) / 1.055) ** 2.4, lit / 12.92)  # sRGB -> linear
    dim = 0.3 * linear  # 30% of the light
    shade = np.where(dim > 0.0031308, 1.055 * dim ** (1 / 2.4) - 0.055, 12.92 * dim)
    assert abs(median_hue(lit) - median_hue(shade)) < 0.05 and lab_of(shade)[0, 0] < lab_of(lit)[0, 0] - 20


def test_orbit_up_is_the_axis_of_a_tilted_orbit():
    rotation = rotation_to_z(np.array([0.3, -0.5, 0.8]))  # a world whose up is along (0.3, -0.5, 0.8)
    up_true = rotation.T @ np.array([0.0, 0.0, 1.0])
    c2w = []
    for t in np.linspace(0, 2 * np.pi, 12, endpoint=False):
        centre = np.array([np.cos(t), np.sin(t), 0.4])
        forward = -centre + np.array([0, 0, 0.4 - 0.2])  # looking slightly down at the plant
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, [0, 0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        m = np.eye(4)
        m[:3, :3] = rotation.T @ np.stack([right, up, -forward], axis=1)  # OpenGL: x right, y up, -z forward
        m[:3, 3] = rotation.T @ centre
        c2w.append(m)
    np.testing.assert_allclose(orbit_up(np.stack(c2w)), up_true, atol=1e-9)
    np.testing.assert_allclose(rotation @ up_true, [0, 0, 1], atol=1e-12)


def test_trusses_are_numbered_from_the_lowest():
    low = np.array([[0.1, 0, 0.3], [0.13, 0, 0.29], [0.16, 0.01, 0.28]])
    high = np.array([[-0.1, 0, 0.6], [-0.13, 0, 0.61]])
    trusses = assign_trusses(np.concatenate([high, low]), np.full(5, 0.03))
    assert trusses.tolist() == [1, 1, 0, 0, 0]


def test_up_axis_follows_process_datas_applied_transform(tmp_path):
    """process-data writes poses after an axis swap A (applied_transform); ns-export --save-world-frame writes the
    cloud before it. The orbit axis, +z in the saved frame here, is A^-1 z = -y in the cloud's frame."""
    import json

    from tomato_nerf.traits.frame import read_scene_frame

    angles = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    frames = []
    for a in angles:  # an orbit about +z at height 0.5, cameras upright (OpenGL +y up ~ +z)
        back = np.array([np.cos(a), np.sin(a), 0.0])  # camera +z points away from the plant
        up = np.array([0.0, 0.0, 1.0])
        right = np.cross(up, back)
        c2w = np.eye(4)
        c2w[:3, :3] = np.stack([right, up, back], axis=1)
        c2w[:3, 3] = 1.2 * back + [0.0, 0.0, 0.5]
        frames.append({"file_path": f"images/{len(frames)}.png", "transform_matrix": c2w.tolist()})
    swap = [[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 0.0]]  # what process-data writes
    path = tmp_path / "transforms.json"
    path.write_text(json.dumps({"frames": frames}))
    assert np.allclose(read_scene_frame(path).up, [0.0, 0.0, 1.0], atol=1e-9)
    path.write_text(json.dumps({"frames": frames, "applied_transform": swap}))
    assert np.allclose(read_scene_frame(path).up, [0.0, -1.0, 0.0], atol=1e-9)


def test_height_stands_on_the_scenes_ground_plane_not_on_haze_below_it(tmp_path):
    """A trained cloud holds haze under the floor (the chain's marker capture: 4 cm below the ground, the height
    3.7 % too tall with the lowest point as ground). With transforms.json's ground plane the height is the top's
    height above it; without one, the lowest point is the ground as before."""
    import json

    from tomato_nerf.traits.frame import Units, plant_frame, read_scene_frame
    from tomato_nerf.traits.plant_shape import plant_shape

    rng = np.random.default_rng(2)
    tilt = np.array([0.0, -np.sin(0.3), np.cos(0.3)])  # the cloud's up, tilted (as SfM's frame is)
    ground_d = -0.4  # up . p - 0.4 = 0 on the floor
    side = np.cross(tilt, [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side)
    height = rng.uniform(0.0, 0.78, 5000)
    across = lambda n: rng.normal(0, 0.05, (n, 1)) * side + rng.normal(0, 0.05, (n, 1)) * [1.0, 0.0, 0.0]  # noqa: E731
    plant = (0.4 + height)[:, None] * tilt + across(5000)
    haze = (0.4 - rng.uniform(0.0, 0.04, 300))[:, None] * tilt + across(300)
    points = np.concatenate([plant, haze])
    frames = [{"file_path": f"images/{k}.png", "transform_matrix": np.eye(4).tolist()} for k in range(3)]
    path = tmp_path / "transforms.json"
    path.write_text(json.dumps({"frames": frames, "ground_plane": {"normal": (2 * tilt).tolist(), "offset": 2 * ground_d}}))
    scene = read_scene_frame(path)
    assert np.allclose(scene.up, tilt) and scene.ground_offset == pytest.approx(ground_d)
    scene = type(scene)(scene.up, scene.up_source, Units(1.0, 0.0, "test"), scene.ground_offset)
    on_ground = plant_frame(points, scene).apply(points)
    assert plant_shape(on_ground).height == pytest.approx(height.max(), abs=1e-9)
    lowest = type(scene)(scene.up, scene.up_source, scene.units)
    assert plant_shape(plant_frame(points, lowest).apply(points)).height > height.max() + 0.03
    path.write_text(json.dumps({"frames": frames, "ground_plane": {"normal": [0.0, 0.0, 0.0], "offset": 1.0}}))
    with pytest.raises(InputError, match="ground_plane"):
        read_scene_frame(path)


def test_small_light_green_clusters_are_not_fruit_in_a_metric_scene():
    """A 12 mm light-green ball (a sunlit leaf patch on a trained cloud) beside a 60 mm red fruit: in metres it is
    under the green fruit's smallest diameter and dropped; in relative units there is no size to judge, so it
    stays."""
    from tomato_nerf.traits.frame import RELATIVE, SceneFrame, Units
    from tomato_nerf.traits.measure import measure_traits
    from tomato_nerf.traits.options import GreenFruitOptions

    rng = np.random.default_rng(4)
    stem = np.stack([rng.normal(0, 0.002, 4000), rng.normal(0, 0.002, 4000), rng.uniform(0, 0.8, 4000)], axis=1)
    red = _spheroid_points([0.12, 0.0, 0.45], 0.03, 0.03, 3000, rng)
    small = _spheroid_points([-0.12, 0.05, 0.55], 0.006, 0.006, 400, rng)
    points = np.concatenate([stem, red, small])
    colours = np.concatenate([np.tile([0.15, 0.35, 0.1], (len(stem), 1)), np.tile([0.8, 0.1, 0.05], (len(red), 1)),
                              np.tile([0.55, 0.8, 0.35], (len(small), 1))])
    assert 2 * 0.006 < GreenFruitOptions().min_diameter_m
    up = np.array([0.0, 0.0, 1.0])
    relative = measure_traits(points, colours, SceneFrame(up, "test", RELATIVE))
    metric = measure_traits(points, colours, SceneFrame(up, "test", Units(1.0, 0.0, "test")))
    assert sorted(f.colour_class for f in relative.fruit) == ["green", "ripening"]
    assert [f.colour_class for f in metric.fruit] == ["ripening"]


def _equatorial_band(centre, radius, half_height, n, noise, rng):
    """A fruit seen only around its middle (its top and bottom hidden by leaves): |z| <= half_height radii."""
    z = rng.uniform(-half_height, half_height, n)
    azimuth = rng.uniform(0, 2 * np.pi, n)
    unit = np.stack([np.sqrt(1 - z * z) * np.cos(azimuth), np.sqrt(1 - z * z) * np.sin(azimuth), z], axis=1)
    return np.asarray(centre) + radius * unit + rng.normal(scale=noise, size=(n, 3))


def test_sphere_fit_holds_where_a_thin_band_leaves_the_spheroid_aspect_free():
    from tomato_nerf.traits.spheroid import fit_sphere

    runaway = 0
    for seed in range(10):
        band = _equatorial_band([0.1, 0.2, 0.3], 0.012, 0.1, 300, 0.0006, np.random.default_rng(seed))
        spheroid = fit_spheroid(band)
        runaway += spheroid is None or not 0.6 <= spheroid.polar_radius / spheroid.equatorial_radius <= 1.35
        sphere = fit_sphere(band)
        assert abs(sphere.equatorial_radius - 0.012) < 3e-4 and sphere.polar_radius == sphere.equatorial_radius
        assert np.linalg.norm(sphere.centre[:2] - [0.1, 0.2]) < 5e-4  # a 2.4 mm high band fixes its height less
        assert abs(sphere.centre[2] - 0.3) < 2e-3
        in_mm = fit_sphere(band * 1000.0)  # the same in any unit
        assert abs(in_mm.equatorial_radius - 1000 * sphere.equatorial_radius) < 1e-3 * in_mm.equatorial_radius
    assert runaway >= 5  # the case the sphere is for: the spheroid's aspect runs off on most of them
    assert fit_sphere(band[:5]) is None


def test_a_ripening_band_is_a_fruit_and_a_green_one_needs_its_spheroid():
    """The sphere is the last resort of ripening colours only: a leaf-green band may be a rolled leaf."""
    from tomato_nerf.traits.fruit import find_fruit

    ripe = green = 0
    for seed in range(10):
        band = _equatorial_band([0.1, 0.2, 0.3], 0.012, 0.1, 300, 0.0006, np.random.default_rng(seed))
        found = find_fruit(band, 0.0015, plant_height=0.8, ripening=True)
        assert len(found) == 1 and abs(found[0].spheroid.equatorial_radius - 0.012) < 3e-4
        ripe += 1
        green += len(find_fruit(band, 0.0015, plant_height=0.8))
    assert ripe == 10 and green <= 5


def test_two_touching_ripening_bands_split_into_two_spheres():
    """Two fruit of one truss seen only around their middles, touching: k-means splits them, and each part is judged
    as a sphere when its spheroid runs off (ripening colours); without the sphere most parts are no fruit."""
    from scipy.spatial import cKDTree

    from tomato_nerf.traits.fruit import _partition

    whole = {False: 0, True: 0}
    for seed in range(10):
        rng = np.random.default_rng(seed)
        points = np.concatenate([_equatorial_band([0.1, 0.2, 0.3], 0.012, 0.1, 300, 0.0006, rng),
                                 _equatorial_band([0.1245, 0.2, 0.3], 0.012, 0.1, 300, 0.0006, rng)])
        for sphere in (False, True):
            parts = _partition(points, 0.0015, 0.08, (points, cKDTree(points)), [], sphere=sphere)
            fruit = [verdict[0] for _, verdict in parts if verdict is not None]
            assert all(abs(f.equatorial_radius - 0.012) < 5e-4 for f in fruit)
            whole[sphere] += len(fruit)
    assert whole[True] >= 17 and whole[False] <= 8
