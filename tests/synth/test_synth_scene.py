"""A rendered synthetic scene: files, conventions (poses, intrinsics, depth), nerfstudio loading, texture."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image
from scipy.spatial import cKDTree

from tomato_nerf.synth import SceneInfo, make_scene
from tomato_nerf.synth.surface_points import read_ply


@pytest.fixture(scope="module")
def small_scene(tmp_path_factory) -> SceneInfo:
    """The size the project's tests use: 32 x 32, 20 views."""
    return make_scene(tmp_path_factory.mktemp("synth") / "small", kind="tomato", views=20, res=32, seed=3, gt_points=20_000)


@pytest.fixture(scope="module")
def sharp_scene(tmp_path_factory) -> SceneInfo:
    """Few views at 128 px, one ray per pixel: pixels small enough to check geometry to millimetres."""
    return make_scene(
        tmp_path_factory.mktemp("synth") / "sharp", kind="cherry", views=3, res=128, seed=1, supersample=1, gt_points=40_000
    )


def _frames(info: SceneInfo):
    meta = json.loads(info.transforms.read_text())
    for frame in meta["frames"]:
        rgb = np.asarray(Image.open(info.path / frame["file_path"]))
        mask = np.asarray(Image.open(info.path / frame["mask_path"]))
        depth = cv2.imread(str(info.path / frame["depth_file_path"]), cv2.IMREAD_ANYDEPTH)
        yield meta, np.array(frame["transform_matrix"]), rgb, mask, depth


def _project(meta, c2w, points):
    """World points -> pixel (row, col) and z-depth, with the OpenGL camera convention of transforms.json."""
    cam = (points - c2w[:3, 3]) @ c2w[:3, :3]
    z = -cam[:, 2]
    u = meta["cx"] + meta["fl_x"] * cam[:, 0] / z
    v = meta["cy"] - meta["fl_y"] * cam[:, 1] / z
    return np.floor(v).astype(int), np.floor(u).astype(int), z


def test_files_and_formats(small_scene):
    info = small_scene
    meta = json.loads(info.transforms.read_text())
    assert meta["camera_model"] in ("OPENCV", "PINHOLE") and meta["w"] == meta["h"] == 32
    assert len(meta["frames"]) == 20 and "ply_file_path" not in meta
    test = [f"images/frame_{k:05d}.png" for k in range(0, 20, 8)]
    assert meta["test_filenames"] == test and meta["val_filenames"] == test
    assert len(meta["train_filenames"]) == 17 and not set(meta["train_filenames"]) & set(test)
    for _, c2w, rgb, mask, depth in _frames(info):
        assert rgb.shape == (32, 32, 3) and rgb.dtype == np.uint8
        assert mask.shape == (32, 32) and mask.dtype == np.uint8 and set(np.unique(mask)) <= {0, 255}
        assert depth.dtype == np.uint16
        np.testing.assert_allclose(c2w[:3, :3] @ c2w[:3, :3].T, np.eye(3), atol=1e-9)
    scene = json.loads(info.scene_json.read_text())
    for key in ("kind", "seed", "plant_height", "bbox_min", "bbox_max", "orbit_radius", "camera_height", "fov_deg", "views", "res"):
        assert key in scene
    assert 0.5 <= scene["plant_height"] <= 1.0 and scene["bbox_min"][2] == 0.0
    assert Image.open(info.preview).size[0] >= 128
    assert SceneInfo.load(info.path).fruit_count == info.fruit_count
    leftovers = [p.name for p in info.path.parent.iterdir() if p.name != info.path.name]
    assert leftovers == [], "temporary folders left behind"


def test_mask_equals_depth_support(small_scene):
    for _, _, _, mask, depth in _frames(small_scene):
        assert np.array_equal(mask == 255, depth > 0)
        assert 0.05 < (mask == 255).mean() < 0.6  # the plant fills a good part of the frame, not all of it


def test_cameras_circle_at_constant_height_looking_at_centre(small_scene):
    info = small_scene
    centres = np.array([c2w[:3, 3] for _, c2w, *_ in _frames(info)])
    np.testing.assert_allclose(centres[:, 2], info.camera_height, atol=1e-9)
    radius = np.linalg.norm(centres[:, :2] - np.array(info.orbit_center[:2]), axis=1)
    np.testing.assert_allclose(radius, info.orbit_radius, rtol=1e-9)
    for _, c2w, *_ in _frames(info):
        to_centre = np.array(info.orbit_center) - c2w[:3, 3]
        np.testing.assert_allclose(-c2w[:3, 2], to_centre / np.linalg.norm(to_centre), atol=1e-9)


def test_gt_points_land_in_masks_at_rendered_depth(sharp_scene):
    """Project the true surface into each view: it falls inside the mask (up to the pixels on the silhouette,
    whose centre ray may miss), rarely in front of the rendered depth, and a good part lies at it."""
    cloud = read_ply(sharp_scene.gt_points)
    for meta, c2w, _, mask, depth in _frames(sharp_scene):
        row, col, z = _project(meta, c2w, cloud.points)
        inside = (row >= 0) & (row < meta["h"]) & (col >= 0) & (col < meta["w"]) & (z > 0)
        assert inside.mean() > 0.99
        row, col, z = row[inside], col[inside], z[inside]
        grown = cv2.dilate(mask, np.ones((3, 3), np.uint8))
        assert (grown[row, col] == 255).mean() > 0.995
        assert (mask[row, col] == 255).mean() > 0.8
        rendered = depth[row, col] / 1000.0
        hit = rendered > 0
        assert (rendered[hit] <= z[hit] + 0.01).mean() > 0.9  # seen behind a surface point: only at silhouettes
        assert (np.abs(rendered[hit] - z[hit]) < 0.005).mean() > 0.3


def test_fruit_depth_is_exact(sharp_scene):
    """Intersect each pixel-centre ray (from transforms.json) with the fruit ellipsoids of scene.json: where a
    fruit is the nearest thing the rendered depth is its exact z-depth, elsewhere something nearer is seen."""
    fruit = json.loads(sharp_scene.scene_json.read_text())["fruit"]
    for meta, c2w, _, mask, depth in _frames(sharp_scene):
        rows, cols = np.mgrid[0 : meta["h"], 0 : meta["w"]]
        cam_dirs = np.stack(
            [(cols + 0.5 - meta["cx"]) / meta["fl_x"], -(rows + 0.5 - meta["cy"]) / meta["fl_y"], -np.ones(rows.shape)], -1
        ).reshape(-1, 3)
        dirs = cam_dirs @ c2w[:3, :3].T  # not normalised: t is then the z-depth itself
        nearest = np.full(len(dirs), np.inf)
        for f in fruit:
            radii = np.array(f["radii"])
            oc = (c2w[:3, 3] - np.array(f["center"])) / radii
            dd = dirs / radii
            a, b, c = (dd * dd).sum(1), dd @ oc, oc @ oc - 1.0
            disc = b * b - a * c
            t = (-b - np.sqrt(np.maximum(disc, 0))) / a
            nearest = np.where((disc > 0) & (t > 0), np.minimum(nearest, t), nearest)
        rendered = depth.reshape(-1) / 1000.0
        on_fruit = np.isfinite(nearest)
        assert on_fruit.sum() > 50
        assert np.all(mask.reshape(-1)[on_fruit] == 255)
        assert np.all(rendered[on_fruit] <= nearest[on_fruit] + 0.0005 + 1e-9)
        seen = np.abs(rendered[on_fruit] - nearest[on_fruit]) <= 0.0005 + 1e-9
        assert seen.mean() > 0.5


def test_depth_back_projects_onto_the_true_surface(sharp_scene):
    cloud = read_ply(sharp_scene.gt_points)
    tree = cKDTree(cloud.points)
    for meta, c2w, _, mask, depth in _frames(sharp_scene):
        rows, cols = np.nonzero(depth)
        z = depth[rows, cols] / 1000.0
        cam = np.stack(
            [(cols + 0.5 - meta["cx"]) / meta["fl_x"] * z, -(rows + 0.5 - meta["cy"]) / meta["fl_y"] * z, -z], axis=1
        )
        world = cam @ c2w[:3, :3].T + c2w[:3, 3]
        dist, _ = tree.query(world)
        # 40k points on ~0.3 m^2: ~3 mm apart; depth is rounded to 1 mm.
        assert np.median(dist) < 0.003 and np.quantile(dist, 0.95) < 0.008


def test_images_have_texture_for_sift(sharp_scene):
    _, _, rgb, mask, _ = next(_frames(sharp_scene))
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    interior = cv2.erode((mask == 255).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    detail = np.abs(grey - cv2.blur(grey, (3, 3)))
    assert interior.sum() > 200
    assert detail[interior].mean() > 2.0  # flat-shaded surfaces give < 1 grey level
    keypoints = cv2.SIFT_create().detect(rgb, (mask == 255).astype(np.uint8) * 255)
    assert len(keypoints) >= 20


def test_nerfstudio_dataparser_loads_splits_masks_and_depth(small_scene):
    from nerfstudio.data.dataparsers.nerfstudio_dataparser import NerfstudioDataParserConfig
    from nerfstudio.data.datasets.depth_dataset import DepthDataset

    parser = NerfstudioDataParserConfig(
        data=small_scene.path, orientation_method="none", center_method="none", auto_scale_poses=False
    ).setup()
    train = parser.get_dataparser_outputs("train")
    assert len(train.image_filenames) == 17 and len(train.mask_filenames) == 17
    assert len(train.metadata["depth_filenames"]) == 17
    for split in ("val", "test"):
        assert [p.name for p in parser.get_dataparser_outputs(split).image_filenames] == [
            f"frame_{k:05d}.png" for k in (0, 8, 16)
        ]
    item = DepthDataset(train)[0]
    assert item["image"].shape == (32, 32, 3) and item["mask"].shape == (32, 32, 1)
    depth_png = cv2.imread(str(train.metadata["depth_filenames"][0]), cv2.IMREAD_ANYDEPTH)
    np.testing.assert_allclose(item["depth_image"][..., 0].numpy(), depth_png / 1000.0, atol=1e-6)
    assert np.array_equal(item["mask"][..., 0].numpy(), depth_png > 0)
    # The poses nerfstudio hands to models are ours (no re-orientation asked): its rays are our rays.
    cameras = train.cameras
    rays = cameras.generate_rays(camera_indices=0)
    c2w = np.array(json.loads(small_scene.transforms.read_text())["frames"][1]["transform_matrix"])  # train[0] = view 1
    np.testing.assert_allclose(rays.origins[0, 0].numpy(), c2w[:3, 3], atol=1e-5)
    d = rays.directions[16, 16].numpy()  # pixel centre (16.5, 16.5) is half a pixel off the optical axis
    meta = json.loads(small_scene.transforms.read_text())
    expected = c2w[:3, :3] @ np.array([0.5 / meta["fl_x"], -0.5 / meta["fl_y"], -1.0])
    np.testing.assert_allclose(d, expected / np.linalg.norm(expected), atol=1e-5)


def test_nerfstudio_default_parser_settings_also_load(small_scene):
    from nerfstudio.data.dataparsers.nerfstudio_dataparser import NerfstudioDataParserConfig

    outputs = NerfstudioDataParserConfig(data=small_scene.path).setup().get_dataparser_outputs("train")
    assert len(outputs.image_filenames) == 17 and outputs.dataparser_scale > 0


def test_gt_points_cover_every_part(small_scene):
    cloud = read_ply(small_scene.gt_points)
    assert 19_000 <= len(cloud.points) <= 20_000
    np.testing.assert_allclose(np.linalg.norm(cloud.normals, axis=1), 1.0, atol=1e-5)
    assert set(np.unique(cloud.part)) == {1, 2, 3, 4, 5}
    fruit_ids = np.unique(cloud.instance[cloud.part == 3])
    assert len(fruit_ids) == small_scene.fruit_count
    lo, hi = np.array(small_scene.bbox_min), np.array(small_scene.bbox_max)
    assert np.all(cloud.points >= lo - 1e-6) and np.all(cloud.points <= hi + 1e-6)
    red = cloud.colors[cloud.part == 3]
    green = cloud.colors[cloud.part == 2]
    assert red[:, 0].mean() > green[:, 0].mean() and green[:, 1].mean() > green[:, 0].mean()


def test_same_seed_same_scene_other_seed_other_scene(tmp_path: Path):
    kwargs = dict(kind="cherry", views=3, res=16, gt_points=2000)
    a = make_scene(tmp_path / "a", seed=5, **kwargs)
    b = make_scene(tmp_path / "b", seed=5, **kwargs)
    c = make_scene(tmp_path / "c", seed=6, **kwargs)
    for name in ("images/frame_00001.png", "depth/frame_00001.png", "gt_points.ply", "transforms.json"):
        assert (a.path / name).read_bytes() == (b.path / name).read_bytes()
    assert (a.path / "gt_points.ply").read_bytes() != (c.path / "gt_points.ply").read_bytes()
    assert not np.array_equal(np.asarray(Image.open(a.path / "images/frame_00001.png")), np.asarray(Image.open(c.path / "images/frame_00001.png")))
