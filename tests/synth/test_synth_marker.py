"""`tomato-nerf synth --marker-size`: a printed ArUco marker on the ground, found by process-data's detector.

The end-to-end scale (process-data with real SfM on such a scene, ~2 min per scene) is measured by
benchmarks/marker_scale.py, not here; these tests check the marker's geometry, that OpenCV finds it where
its true corners project, and that it is not plant.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tomato_nerf.capture.markers import detect_markers, marker_detector
from tomato_nerf.capture.triangulation import frame_cameras
from tomato_nerf.errors import InputError
from tomato_nerf.synth.marker import GroundMarker
from tomato_nerf.synth.scene import make_scene

SEED = 7  # the benchmark reports seeds 201 and 202


@pytest.fixture(scope="module")
def marker_scene(tmp_path_factory):
    """24 views at 256 px, supersample 1, a 0.10 m marker id 3 (~6 s)."""
    path = tmp_path_factory.mktemp("marker") / "scene"
    make_scene(path, views=24, res=256, seed=SEED, supersample=1, gt_points=3000, marker_size=0.10, marker_id=3)
    return path


def _meta(path: Path) -> dict:
    return json.loads((path / "scene.json").read_text())


def test_true_corners_are_a_square_on_the_ground_beside_the_pot(marker_scene):
    meta = _meta(marker_scene)
    marker = meta["marker"]
    corners = np.array(marker["corners"])
    assert marker["id"] == 3 and marker["dictionary"] == "DICT_4X4_50" and marker["size"] == 0.10
    assert np.allclose(corners[:, 2], 0.0)
    sides = np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1)
    assert np.allclose(sides, 0.10, atol=1e-9)
    assert np.linalg.norm(corners[0] - corners[2]) == pytest.approx(0.10 * np.sqrt(2), abs=1e-9)
    sheet = np.array(marker["sheet_corners"])  # two cells (size / 6 each) of white margin around the black square
    assert np.allclose(np.linalg.norm(sheet - np.roll(sheet, -1, axis=0), axis=1), 0.10 * 10 / 6, atol=1e-9)
    pot = meta["pot"]
    assert np.hypot(sheet[:, 0], sheet[:, 1]).min() > max(pot["radius_top"], pot["radius_bottom"])  # not under the pot
    assert marker["views_seeing_whole_sheet"] >= 0.6 * meta["views"]  # most views see all of it


def test_opencv_finds_the_marker_on_its_true_corners(marker_scene):
    """detect_markers (process-data's) finds id 3 in most views, corners within ~1 px of the projected truth
    (measured on seed 7: 16 of 24 views, the whole sheet in 18; corners 0.27 px off on average, 0.77 px at most)."""
    marker = _meta(marker_scene)["marker"]
    truth = np.array(marker["corners"])
    detector = marker_detector("DICT_4X4_50")
    cameras = frame_cameras(json.loads((marker_scene / "transforms.json").read_text()))
    errors, found = [], 0
    for name, camera in sorted(cameras.items()):
        seen = detect_markers(detector, np.asarray(Image.open(marker_scene / "images" / name)), camera)
        assert set(seen) <= {3}
        if 3 in seen:
            found += 1
            errors.append(np.linalg.norm(seen[3] - camera.project(truth), axis=1))  # same corner order as OpenCV's
    errors = np.concatenate(errors)
    assert found >= 0.5 * len(cameras)
    assert errors.mean() < 0.5 and errors.max() < 1.5


@pytest.mark.parametrize("background", ["infinity", "near"])
def test_marker_is_not_plant_and_is_hidden_by_it(tmp_path, background):
    """The same cameras rendered with and without the marker: masks and depth identical, colour changed only on
    pixels whose centre ray meets the sheet before any plant surface, and on most of those."""
    from tomato_nerf.synth.cameras import fit_orbit_radius, orbit_cameras
    from tomato_nerf.synth.plant import build_plant
    from tomato_nerf.synth.raycast import PinholeGrid, cast
    from tomato_nerf.synth.render import Renderer
    from tomato_nerf.synth.surroundings import build_surroundings

    plant = build_plant("tomato", SEED)
    lo, hi = plant.aabb()
    centre = 0.5 * (lo + hi)
    marker = GroundMarker(0.10, 0, np.array([0.22, 0.0, 0.0]), 0.3)
    radius = fit_orbit_radius(np.r_[np.array([lo, hi]), marker.sheet_corners()], centre, 50.0, 10.0)
    # six views around it: the marker in front of the pot, beside it, behind it (partly hidden)
    cameras = orbit_cameras(centre, radius, centre[2] + radius * np.tan(np.radians(10.0)), 6, 96, 50.0)
    surroundings = build_surroundings("tomato", SEED, radius, plant) if background == "near" else None
    plain = Renderer(plant, SEED, cameras, 1, surroundings=surroundings)
    printed = Renderer(plant, SEED, cameras, 1, surroundings=surroundings, marker=marker)
    hidden_somewhere, seen = False, 0
    for camera in cameras:
        a, b = plain.render(camera), printed.render(camera)
        assert np.array_equal(a.mask, b.mask) and np.array_equal(a.depth, b.depth)
        grid = PinholeGrid(camera, 1)
        origin, dirs = grid.rays_at(np.arange(camera.width * camera.height))
        t_sheet = marker.intersect(origin, dirs).reshape(camera.height, camera.width)
        t_plant = cast(list(plant.groups().values()), grid).t
        on_sheet = t_sheet < t_plant
        hidden_somewhere |= bool(np.any(np.isfinite(t_sheet) & ~on_sheet))
        changed = np.any(a.rgb != b.rgb, axis=-1)
        assert not np.any(changed & ~on_sheet)
        assert changed.sum() >= 0.8 * on_sheet.sum()
        seen += int(on_sheet.sum() > 20)
    assert seen >= 4
    assert hidden_somewhere  # the plant or pot hides part of the sheet in one of the views


def test_marker_leaves_the_plant_truth_alone(tmp_path, marker_scene):
    plain = tmp_path / "plain"
    make_scene(plain, views=2, res=16, seed=SEED, supersample=1, gt_points=3000)
    for name in ("gt_points.ply", "traits_truth.json"):
        assert (plain / name).read_bytes() == (marker_scene / name).read_bytes()
    assert "marker" not in _meta(plain)


@pytest.mark.parametrize(
    "kwargs, message",
    [({"marker_size": -0.1}, "--marker-size must be between 0 and 0.5 m"), ({"marker_size": 0.1, "marker_id": 50}, "--marker-id must be between 0 and 49")],
)
def test_bad_marker_flags_fail_in_one_line(tmp_path, kwargs, message):
    with pytest.raises(InputError, match=message):
        make_scene(tmp_path / "scene", views=2, res=16, **kwargs)
    assert not (tmp_path / "scene").exists()
