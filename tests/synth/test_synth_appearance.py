"""``--specular`` (glossy fruit) and ``--exposure-drift`` (per-frame gains): view- and frame-dependent, masks unchanged."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from tomato_nerf.synth import make_scene
from tomato_nerf.synth.appearance import specular
from tomato_nerf.synth.cameras import orbit_cameras
from tomato_nerf.synth.lighting import srgb_to_linear, sun_direction
from tomato_nerf.synth.plant import build_plant
from tomato_nerf.synth.raycast import PinholeGrid, cast

SCENE = dict(kind="tomato", views=3, res=32, seed=4, gt_points=2000, supersample=1)


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    root = tmp_path_factory.mktemp("appearance")
    return (
        make_scene(root / "plain", **SCENE),
        make_scene(root / "glossy", specular=True, **SCENE),
        make_scene(root / "drift", exposure_drift=True, **SCENE),
    )


def _image(info, sub, k):
    return np.asarray(Image.open(info.path / sub / f"frame_{k:05d}.png")).astype(int)


def test_highlight_depends_on_the_view():
    """Catches a 'specular' term that is view-independent (e.g. computed from the normal and sun alone)."""
    sun = sun_direction()
    n = np.tile(sun, (2, 1))  # a surface facing the sun
    views = np.array([-sun, -(sun + np.array([0.8, 0.0, 0.0])) / np.linalg.norm(sun + np.array([0.8, 0.0, 0.0]))])
    spec = specular(n, views, sun)
    assert spec[0] > 0.5 and spec[1] < 0.5 * spec[0]
    assert specular(n, -views, sun).max() == 0.0  # seen from behind the surface: none


def test_specular_brightens_fruit_only(scenes):
    """Catches highlights on the wrong parts (leaves, pot, floor), highlights that never appear, and masks that change."""
    plain, glossy, _ = scenes
    meta = json.loads(glossy.scene_json.read_text())
    assert meta["specular"] is True and json.loads(plain.scene_json.read_text())["specular"] is False
    plant = build_plant("tomato", 4)
    cameras = orbit_cameras(np.array(plain.orbit_center), plain.orbit_radius, plain.camera_height, 3, 32, plain.fov_deg)
    brighter = 0
    for k, cam in enumerate(cameras):
        a, b = _image(plain, "images", k), _image(glossy, "images", k)
        assert np.array_equal(_image(plain, "masks", k), _image(glossy, "masks", k))
        assert (b >= a).all()  # a highlight only adds light
        hits = cast(list(plant.groups().values()), PinholeGrid(cam, 1))
        fruit = hits.group == list(plant.groups()).index("fruit")
        changed = np.abs(b - a).max(axis=2) > 0
        assert not (changed & ~fruit).any()
        brighter += int((np.abs(b - a).max(axis=2) > 20).sum())
    assert brighter > 0, "no visible highlight in any view"


def test_exposure_drift_gains_are_applied_and_recorded(scenes):
    """Catches gains that are not applied, applied to the wrong frame, or not recorded (later code needs them)."""
    plain, _, drift = scenes
    gains = np.array(json.loads(drift.scene_json.read_text())["exposure_gains"])
    assert gains.shape == (3, 3) and np.ptp(gains[:, 1]) > 0.01
    for k in range(3):
        assert np.array_equal(_image(plain, "masks", k), _image(drift, "masks", k))
        a, b = srgb_to_linear(_image(plain, "images", k) / 255.0), srgb_to_linear(_image(drift, "images", k) / 255.0)
        ok = (a > 0.05) & (a < 0.7) & (b < 0.95)
        ratio = np.array([np.median((b / np.maximum(a, 1e-6))[..., c][ok[..., c]]) for c in range(3)])
        np.testing.assert_allclose(ratio, gains[k], rtol=0.03)
