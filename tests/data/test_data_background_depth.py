"""The background model follows the data: near (parallax) vs far (direction-only), from the images alone."""

from __future__ import annotations

import copy
import math

import pytest
import torch

from tomato_nerf.data.background_depth import (
    NEAR_RATIO,
    background_evidence,
    camera_directions,
    dilate,
    project_directions,
)


def _scene_model(path):
    from nerfstudio.configs.method_configs import all_methods

    from tomato_nerf.data.multiscale_datamanager import store_scene_model

    config = copy.deepcopy(all_methods["tomato-nerf-fast"]).pipeline.datamanager
    config.data = path
    return store_scene_model(config)


@pytest.fixture(scope="module")
def far_scenes(tmp_path_factory):
    """The near scene's plant and cameras before a backdrop at infinity, plain and with exposure drift + gloss."""
    from tomato_nerf.synth import make_scene

    root = tmp_path_factory.mktemp("far_scenes")
    common = dict(kind="tomato", views=24, res=64, seed=5, supersample=1, gt_points=2000)
    return (
        make_scene(root / "plain", **common).path,
        make_scene(root / "drift", exposure_drift=True, specular=True, **common).path,
    )


def test_a_near_background_gets_the_3d_field_and_says_why(near_plant_scene):
    scene_model = _scene_model(near_plant_scene)
    assert scene_model.background == "volume"
    assert "near" in scene_model.background_reason and "ratio" in scene_model.background_reason


def test_a_background_at_infinity_keeps_the_direction_only_field_even_with_exposure_drift(far_scenes):
    for path in far_scenes:
        scene_model = _scene_model(path)
        assert scene_model.background == "direction", (path, scene_model.background_reason)


def test_the_ratio_separates_the_two_kinds_with_margin(near_plant_scene, far_scenes):
    ratios = {}
    for name, path in (("near", near_plant_scene), ("far", far_scenes[0])):
        reason = _scene_model(path).background_reason
        ratios[name] = float(reason.split("ratio ")[1].split(",")[0])
    assert ratios["near"] > NEAR_RATIO * 1.4 and ratios["far"] < NEAR_RATIO / 2, ratios


def _camera(position, look_at=(0.0, 0.0, 0.0)):
    """OpenGL camera-to-world looking from ``position`` at ``look_at`` (z up)."""
    position, target = torch.tensor(position), torch.tensor(look_at)
    back = position - target
    back = back / back.norm()
    right = torch.linalg.cross(torch.tensor([0.0, 0.0, 1.0]), back)
    right = right / right.norm()
    up = torch.linalg.cross(back, right)
    return torch.cat([torch.stack([right, up, back], dim=1), position[:, None]], dim=1)


def test_directions_round_trip_through_the_projection_at_infinity():
    c2w = _camera((2.0, 0.5, 0.3))
    intrinsics = torch.tensor([40.0, 42.0, 31.5, 30.0])
    pixels = torch.rand(100, 2) * 60
    back, in_front = project_directions(c2w, intrinsics, camera_directions(c2w, intrinsics, pixels))
    assert bool(in_front.all()) and torch.allclose(back, pixels, atol=1e-3)
    behind, in_front = project_directions(c2w, intrinsics, -camera_directions(c2w, intrinsics, pixels))
    assert not bool(in_front.any())


def test_a_background_painted_on_the_sky_is_far_and_one_painted_on_a_near_wall_is_near():
    """Two cameras 0.5 apart; the background colour is a function of the direction (sky) or of the point where
    the ray meets the plane x = -3 (a wall): the test must tell them apart without knowing which it is."""
    c2ws = torch.stack([_camera((2.0, -0.25, 0.0), (-3.0, -0.25, 0.0)), _camera((2.0, 0.25, 0.0), (-3.0, 0.25, 0.0))])
    intrinsics = torch.tensor([[48.0, 48.0, 32.0, 32.0]] * 2)
    rows, columns = torch.meshgrid(torch.arange(64), torch.arange(64), indexing="ij")
    pixels = torch.stack([columns.flatten(), rows.flatten()], dim=-1).float() + 0.5

    def texture(a, b):
        return torch.stack([0.5 + 0.4 * torch.sin(7 * a), 0.5 + 0.4 * torch.cos(5 * b), 0.5 + 0.2 * torch.sin(3 * a + 4 * b)], -1)

    results = {}
    for kind in ("sky", "wall"):
        images = []
        for c2w, k in zip(c2ws, intrinsics):
            directions = camera_directions(c2w, k, pixels)
            directions = directions / directions.norm(dim=-1, keepdim=True)
            if kind == "sky":
                colours = texture(torch.atan2(directions[:, 1], -directions[:, 0]) * 3, directions[:, 2] * 3)
            else:
                t = (-3.0 - c2w[0, 3]) / directions[:, 0]
                hit = c2w[:3, 3] + t[:, None] * directions
                colours = texture(hit[:, 1], hit[:, 2])
            images.append(colours.reshape(64, 64, 3))
        masks = [dilate(torch.zeros(64, 64, dtype=torch.bool), 2)] * 2
        results[kind] = background_evidence(images, masks, c2ws, intrinsics)
    assert results["sky"].kind == "far" and results["sky"].ratio < 0.1, results["sky"]
    assert results["wall"].kind == "near" and results["wall"].ratio > NEAR_RATIO, results["wall"]


def test_cameras_that_only_rotate_give_no_evidence():
    c2w = _camera((0.0, 0.0, 0.0), (1.0, 0.0, 0.0))
    turned = _camera((0.0, 0.0, 0.0), (math.cos(0.2), math.sin(0.2), 0.0))
    images = [torch.rand(32, 32, 3)] * 2
    masks = [torch.zeros(32, 32, dtype=torch.bool)] * 2
    assert background_evidence(images, masks, torch.stack([c2w, turned]), torch.tensor([[30.0, 30.0, 16.0, 16.0]] * 2)) is None
