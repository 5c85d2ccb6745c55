"""``--background near``: floor, walls and neighbour plants with parallax; masks and truth stay the target's."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import tyro
from PIL import Image

from tomato_nerf.errors import InputError
from tomato_nerf.synth import SceneInfo, make_scene
from tomato_nerf.synth.cameras import PinholeCamera, focal_from_fov, look_at
from tomato_nerf.synth.command import Synth
from tomato_nerf.synth.plant import build_plant
from tomato_nerf.synth.render import Renderer
from tomato_nerf.synth.surface_points import read_ply
from tomato_nerf.synth.surroundings import build_surroundings

# sha256 of images/, masks/, depth/ of the scene below, computed with the renderer before --background existed.
INFINITY_SHA256 = "04bcb87e5fbc1d636dfc4be76eb6e9e53c6a76678f12044b01eda7733e007364"
SCENE = dict(kind="tomato", views=3, res=24, seed=2, gt_points=2000, supersample=3)


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    for sub in ("images", "masks", "depth"):
        for f in sorted((path / sub).iterdir()):
            h.update(f.read_bytes())
    return h.hexdigest()


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """The same plant and cameras, once in front of the environment at infinity, once with the near background."""
    root = tmp_path_factory.mktemp("near")
    return make_scene(root / "inf", **SCENE), make_scene(root / "near", background="near", **SCENE)


def test_infinity_is_byte_identical_to_before(pair):
    """Catches a refactor of the renderer (or a new default) that changes the scenes every benchmark number was measured on."""
    inf, _ = pair
    assert inf.background == "infinity"
    assert _digest(inf.path) == INFINITY_SHA256


def test_near_changes_the_background_but_not_the_masks_depth_or_truth(pair):
    """Catches neighbours, floor or walls leaking into the masks / depth / gt_points, or a near option that renders nothing new."""
    inf, near = pair
    for sub in ("masks", "depth"):
        for f in sorted((inf.path / sub).iterdir()):
            assert f.read_bytes() == (near.path / sub / f.name).read_bytes(), f"{sub}/{f.name} differs"
    a, b = read_ply(inf.gt_points), read_ply(near.gt_points)
    np.testing.assert_array_equal(np.asarray(a.points), np.asarray(b.points))
    changed = 0
    for f in sorted((inf.path / "images").iterdir()):
        rgb_inf, rgb_near = np.asarray(Image.open(f)).astype(int), np.asarray(Image.open(near.path / "images" / f.name)).astype(int)
        mask = np.asarray(Image.open(inf.path / "masks" / f.name)) > 0
        changed += int((np.abs(rgb_inf - rgb_near).max(axis=2)[~mask] > 10).sum())
    assert changed > 0.5 * 3 * 24 * 24 * 0.4  # most background pixels look different


def test_background_kind_is_recorded(pair):
    """Catches a scene.json / SceneInfo that cannot tell later code (benchmark, background model) which background it has."""
    inf, near = pair
    assert SceneInfo.load(inf.path).background == "infinity" and SceneInfo.load(near.path).background == "near"
    meta = json.loads(near.scene_json.read_text())
    assert meta["background"] == "near" and len(meta["surroundings"]["neighbours"]) >= 3
    assert "surroundings" not in json.loads(inf.scene_json.read_text())
    assert 1.5 <= min(np.hypot(*n["position"][:2]) for n in meta["surroundings"]["neighbours"]) <= 3.0
    with pytest.raises(InputError, match="background"):
        make_scene(near.path.parent / "bad", background="sky", **SCENE)
    args = [str(near.path.parent / "cli"), "--background", "near", "--specular", "--exposure-drift", "--views", "2", "--res", "8", "--gt-points", "500"]
    info = tyro.cli(Synth, args=args).main()
    assert (info.background, info.specular, info.exposure_drift) == ("near", True, True)
    assert len(json.loads(info.scene_json.read_text())["exposure_gains"]) == 2


def _down(x: float, y: float, height: float, res: int = 32) -> PinholeCamera:
    """Camera looking straight down (rotation identity: image x = world x, image up = world y)."""
    c2w = np.eye(4)
    c2w[:3, 3] = (x, y, height)
    f = focal_from_fov(res, 50.0)
    return PinholeCamera(res, res, f, f, res / 2, res / 2, c2w)


def _towards(centre: np.ndarray, res: int = 32) -> PinholeCamera:
    """Camera 1.2 m towards -y from ``centre``, 0.2 m higher, looking at it."""
    f = focal_from_fov(res, 50.0)
    return PinholeCamera(res, res, f, f, res / 2, res / 2, look_at(centre - np.array([0.0, 1.2, -0.2]), centre))


@pytest.fixture(scope="module")
def worlds():
    """Cameras, and renderers of one plant without / with its surroundings (one ray per pixel)."""
    plant = build_plant("tomato", 2)
    sur = build_surroundings("tomato", 2, 1.2, plant)
    lo, hi = plant.aabb()
    target, neighbour = 0.5 * (lo + hi), sur.neighbours[1].offset + np.array([0.0, 0.0, 0.45])
    cameras = {"down": _down(1.1, 0.0, 1.0), "target": _towards(target), "neighbour": _towards(neighbour)}
    views = list(cameras.values())
    return cameras, Renderer(plant, 2, views, 1), Renderer(plant, 2, views, 1, surroundings=sur)


def test_floor_has_parallax(worlds):
    """Catches a background that still depends on the ray direction alone (no parallax), and a floor texture
    that is not a fixed 3D surface: two cameras looking down in the same direction, one moved by k pixels'
    worth of floor, see the same floor shifted by exactly k pixels; at infinity they see the same image."""
    cameras, far, near = worlds
    f, height, k = focal_from_fov(32, 50.0), 1.0, 5
    a, b = cameras["down"], _down(1.1 + k * height / f, 0.0, height)
    ra, rb = near.render(a), near.render(b)
    assert not ra.mask.any() and not rb.mask.any()
    img_a, img_b = ra.rgb.astype(int), rb.rgb.astype(int)
    assert img_a.std() > 3  # textured, not a flat colour
    assert np.abs(img_b[:, :-k] - img_a[:, k:]).mean() < 1.0  # the same floor points, moved as near points do
    assert np.abs(img_b - img_a).mean() > 3.0  # the same directions see different floor
    assert np.array_equal(far.render(a).rgb, far.render(b).rgb)  # direction only: no parallax


def test_neighbours_are_drawn_but_never_masked(worlds):
    """Catches a mask that marks any plant hit (neighbours included) instead of the target's nearest hits,
    and neighbours that are not rendered at all."""
    cameras, far, near = worlds
    seen = near.render(cameras["neighbour"])  # neighbour 1: the row at +y, straight behind the target from -y
    assert not seen.mask.any() and not seen.depth.any()
    green = (seen.rgb[..., 1].astype(int) - seen.rgb[..., 0]) > 15
    assert green.mean() > 0.05, "the neighbour plant should fill part of the view"
    behind, alone = near.render(cameras["target"]), far.render(cameras["target"])
    assert np.array_equal(behind.mask, alone.mask) and np.array_equal(behind.depth, alone.depth)
    assert np.array_equal(behind.rgb[behind.mask], alone.rgb[alone.mask])  # the target's pixels are the target's
