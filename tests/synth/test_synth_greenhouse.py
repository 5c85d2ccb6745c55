"""Greenhouse-like captures: ``--background-texture regular`` (periodic floor / walls, copies of the target),
look-alike neighbours in view, the smooth hand-held path (``--wobble``) and ``--video`` (frame k = view k).

Seeds 3 and 4 here; the capture benchmark reports seeds 101 and 102."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import tyro
from PIL import Image

from tomato_nerf.errors import InputError
from tomato_nerf.synth import SceneInfo, make_scene
from tomato_nerf.synth.cameras import fit_orbit_radius, orbit_cameras, wobble_offsets
from tomato_nerf.synth.command import Synth
from tomato_nerf.synth.plant import build_plant
from tomato_nerf.synth.surface_points import sample_surface
from tomato_nerf.synth.surroundings import HIT_FLOOR, HIT_WALL, POST, TILE, build_surroundings
from tomato_nerf.synth.video import VIDEO_FILE
from tomato_nerf.synth.visibility import neighbour_visibility

SEED = 3


@pytest.fixture(scope="module")
def orbit():
    """The seed-3 tomato, its 40-view orbit (as make_scene places it) and both kinds of surroundings."""
    plant = build_plant("tomato", SEED)
    lo, hi = plant.aabb()
    centre = 0.5 * (lo + hi)
    radius = fit_orbit_radius(sample_surface(plant, 4000, SEED).points, centre, 50.0, 10.0, 0.92)
    cameras = orbit_cameras(centre, radius, centre[2] + radius * np.tan(np.radians(10.0)), 40, 256, 50.0)
    surroundings = {t: build_surroundings("tomato", SEED, radius, plant, t) for t in ("random", "regular")}
    return plant, cameras, surroundings


def _away_from_pots(points: np.ndarray, surroundings, margin: float = 0.4) -> np.ndarray:
    centres = np.array([[0.0, 0.0]] + [n.offset[:2] for n in surroundings.neighbours])
    return np.linalg.norm(points[:, None, :2] - centres[None], axis=-1).min(axis=1) > margin


def test_regular_floor_and_walls_repeat_exactly(orbit):
    """Catches a 'regular' texture that is not periodic (every tile / pane the same pattern) and a random one that is."""
    _, _, sur = orbit
    rng = np.random.default_rng(0)
    regular, random = sur["regular"], sur["random"]
    lim = regular.half_x - 2 * TILE
    floor = np.column_stack([rng.uniform(-lim, lim - TILE, 4000), rng.uniform(-lim, lim - 2 * TILE, 4000), np.zeros(4000)])
    shifted = floor + np.array([TILE, 2 * TILE, 0.0])
    keep = _away_from_pots(floor, regular) & _away_from_pots(shifted, regular)
    kind = np.full(keep.sum(), HIT_FLOOR)
    a, b = regular.albedo(floor[keep], kind), regular.albedo(shifted[keep], kind)
    assert np.abs(a - b).max() < 1e-4
    assert a.std(axis=0).mean() > 0.03  # a pattern (grout lines, mottling), not a flat colour
    grout = (np.abs(a - a.mean(axis=0)).sum(axis=1) > 0.3).mean()
    assert 0.03 < grout < 0.3, grout  # thin grout lines: ~8 % of the floor
    inside = (np.abs(floor[:, :2]) < random.half_x - 0.5).all(axis=1) & (np.abs(shifted[:, :2]) < random.half_y - 0.5).all(axis=1)
    keep_r = keep & inside & _away_from_pots(floor, random) & _away_from_pots(shifted, random)
    kind_r = np.full(keep_r.sum(), HIT_FLOOR)
    assert np.abs(random.albedo(floor[keep_r], kind_r) - random.albedo(shifted[keep_r], kind_r)).mean() > 0.02
    # a wall: y = +half_y, along x; shifting by one post pitch gives the same colours, at every height
    x = rng.uniform(-lim, lim - POST, 3000)
    z = rng.uniform(0.0, regular.wall_height, 3000)
    wall = np.column_stack([x, np.full_like(x, regular.half_y), z])
    kind_w = np.full(len(x), HIT_WALL)
    a = regular.albedo(wall, kind_w)
    assert np.abs(a - regular.albedo(wall + np.array([POST, 0.0, 0.0]), kind_w)).max() < 1e-4
    side = np.column_stack([np.full_like(x, -regular.half_x), x, z])  # the other walls carry the same panes
    assert np.abs(a - regular.albedo(side, kind_w)).max() < 1e-4
    assert a.std(axis=0).mean() > 0.05


def test_regular_neighbours_are_copies_of_the_target_on_a_grid(orbit):
    """Catches look-alikes of another seed or orientation, a camera orbit that runs into a neighbour, and walls inside the grid."""
    plant, cameras, sur = orbit
    regular = sur["regular"]
    assert len(regular.neighbours) == 8
    for n in regular.neighbours:
        assert n.seed == SEED and n.plant.kind == plant.kind
        np.testing.assert_array_equal(n.plant.fruit.centers, plant.fruit.centers)
        np.testing.assert_array_equal(n.plant.leaflets.centers, plant.leaflets.centers)
    offsets = np.array([n.offset for n in regular.neighbours])
    spacing = np.abs(offsets[:, :2]).max()
    assert spacing / TILE == pytest.approx(round(spacing / TILE))  # every pot on the same spot of its tile
    assert set(np.round(offsets[:, :2].ravel() / spacing).astype(int)) == {-1, 0, 1}
    _, reach = plant.bounding_sphere()
    orbit_radius = np.hypot(*cameras[0].position[:2] - 0.5 * (plant.aabb()[0] + plant.aabb()[1])[:2])
    assert spacing - reach > orbit_radius + 0.25
    assert regular.half_x > spacing + 0.9 and regular.half_y > spacing + 0.9
    assert {n.seed for n in sur["random"].neighbours}.isdisjoint({SEED})  # random: other seeds


@pytest.mark.parametrize("texture", ["random", "regular"])
def test_at_least_four_neighbours_are_seen_and_one_stands_behind(orbit, texture):
    """Catches neighbours placed where no camera of the 40-view orbit sees them (the captures would not test
    look-alikes), and no view with a neighbour straight behind the target."""
    plant, cameras, sur = orbit
    visibility = neighbour_visibility(plant, sur[texture], cameras)
    seen = [v for v in visibility if v["views_visible"] >= 3]
    assert len(seen) >= 4, visibility
    assert sum(v["views_behind"] for v in visibility) >= 2, visibility
    assert max(v["max_fraction"] for v in visibility) > 0.01  # at least one fills > 1 % of a view


def test_wobble_is_a_smooth_closed_path():
    """Catches random per-view offsets (a video would jump), a path that does not close on itself, and
    a wobble that moves the cameras when it is 0."""
    views, amplitude = 80, 0.05
    dh, dr = wobble_offsets(views, amplitude)
    assert np.abs(dh).max() == pytest.approx(amplitude, rel=0.02) and np.abs(dr).max() == pytest.approx(amplitude, rel=0.02)
    steps = np.abs(np.diff(np.r_[dh, dh[:1]]))  # including the last -> first step
    assert steps.max() < 2 * np.pi * 3 * amplitude / views * 1.01
    centre = np.array([0.0, 0.0, 0.4])
    plain = orbit_cameras(centre, 1.0, 0.6, views, 32, 50.0)
    wobbly = orbit_cameras(centre, 1.0, 0.6, views, 32, 50.0, wobble=amplitude)
    radius = np.array([np.hypot(*c.position[:2]) for c in wobbly])
    height = np.array([c.position[2] for c in wobbly])
    np.testing.assert_allclose(radius - 1.0, dr, atol=1e-12)
    np.testing.assert_allclose(height - 0.6, dh, atol=1e-12)
    assert all(np.array_equal(a.c2w, b.c2w) for a, b in zip(plain, orbit_cameras(centre, 1.0, 0.6, views, 32, 50.0, wobble=0.0)))
    forward = np.array([c.forward for c in wobbly])  # still looking at the centre
    to_centre = centre - np.array([c.position for c in wobbly])
    np.testing.assert_allclose(forward, to_centre / np.linalg.norm(to_centre, axis=1, keepdims=True), atol=1e-12)


@pytest.fixture(scope="module")
def video_scene(tmp_path_factory):
    """A small regular scene with a video, through the CLI."""
    out = tmp_path_factory.mktemp("greenhouse") / "video"
    args = [str(out), "--background", "near", "--background-texture", "regular", "--video", "--wobble", "0.04",
            "--views", "6", "--res", "48", "--seed", "4", "--supersample", "1", "--gt-points", "500"]
    return tyro.cli(Synth, args=args).main()


def test_the_video_frames_are_the_views_in_order(video_scene, tmp_path):
    """Catches a video whose frame k is not view k (what process-data video --every 1 is scored by), dropped
    or repeated frames, and heavy compression loss (CRF 14 at 256 px: mean |error| 2.7 / 255); and options that are not recorded."""
    from tomato_nerf.capture.frames import extract_video_frames
    from tomato_nerf.metrics.capture_scoring import view_name

    info = SceneInfo.load(video_scene.path)
    assert (info.background, info.background_texture, info.video, info.wobble) == ("near", "regular", True, 0.04)
    meta = json.loads(info.scene_json.read_text())
    assert meta["surroundings"]["texture"] == "regular" and len(meta["surroundings"]["visibility"]) == 8
    frames = extract_video_frames(info.path / VIDEO_FILE, tmp_path / "frames", every=1)
    assert len(frames.names) == info.views and frames.sources[0] == f"{VIDEO_FILE}#0"
    for name, source in zip(frames.names, frames.sources):
        decoded = np.asarray(Image.open(tmp_path / "frames" / name)).astype(float)
        errors = [np.abs(decoded - np.asarray(Image.open(p)).astype(float)).mean() for p in sorted(info.images_dir.iterdir())]
        best = int(np.argmin(errors))
        assert view_name(source) == f"frame_{best:05d}.png", (source, errors)
        assert errors[best] < 6.0 and sorted(errors)[1] > 2 * errors[best], errors  # measured: 3.3-4.7 vs >= 27 (48 px, one ray per pixel)


def test_bad_texture_and_wobble_settings_are_input_errors(tmp_path: Path):
    """Catches a regular texture silently ignored in front of the background at infinity, and out-of-range wobble."""
    tiny = dict(views=2, res=8, gt_points=500, supersample=1)
    for overrides, words in [
        (dict(background_texture="regular"), r"--background-texture regular needs --background near"),
        (dict(background="near", background_texture="tiles"), r"unknown --background-texture"),
        (dict(wobble=0.5), r"--wobble"),
        (dict(wobble=-0.01), r"--wobble"),
    ]:
        with pytest.raises(InputError, match=words) as error:
            make_scene(tmp_path / "s", **{**tiny, **overrides})
        assert "\n" not in str(error.value)
    assert not (tmp_path / "s").exists()
