"""Plant box: hull / box math on hand-made cases, and the box the data manager attaches to a scene."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from nerfstudio.cameras.cameras import Cameras, CameraType
from tests.data.conftest import build_datamanager
from tests.data.data_scene_factory import (
    SPHERE_CENTRE,
    SPHERE_RADIUS,
    look_at_c2w,
    render_sphere,
    sphere_surface_points,
    to_normalised_frame,
)
from tomato_nerf.data import plant_box as pb
from tomato_nerf.errors import InputError


def _project(points, c2w, fx, fy, cx, cy):
    """The pinhole projection plant_box's docstring states (and carve_hull implements inline, in numpy):
    p_c = R^T (p - t); depth = -z_c; u = cx + fx x_c / depth; v = cy - fy y_c / depth."""
    local = (points - c2w[:3, 3]) @ c2w[:3, :3]
    depth = -local[:, 2]
    return torch.stack([cx + fx * local[:, 0] / depth, cy - fy * local[:, 1] / depth], dim=-1), depth


def test_projection_convention_of_plant_box_inverts_nerfstudio_rays():
    """Catches a convention (OpenGL -z forward, v down) that disagrees with the rays nerfstudio generates."""
    c2w = look_at_c2w([1.5, -2.0, 1.0], target=[0.1, 0.2, -0.1])
    fx, fy, cx, cy, w, h = 40.0, 44.0, 17.0, 13.5, 36, 28
    camera = Cameras(
        camera_to_worlds=torch.tensor(c2w[:3], dtype=torch.float32)[None],
        fx=fx, fy=fy, cx=cx, cy=cy, width=w, height=h, camera_type=CameraType.PERSPECTIVE,
    )
    rays = camera.generate_rays(camera_indices=0)  # [h, w] rays through pixel centres
    t = torch.linspace(0.5, 3.0, h * w).reshape(h, w, 1)
    points = (rays.origins + t * rays.directions).reshape(-1, 3)
    uv, depth = _project(points, camera.camera_to_worlds[0], fx, fy, cx, cy)
    v, u = torch.meshgrid(torch.arange(h) + 0.5, torch.arange(w) + 0.5, indexing="ij")
    torch.testing.assert_close(uv, torch.stack([u, v], -1).reshape(-1, 2), atol=1e-3, rtol=0)
    assert torch.all(depth > 0)


def _axis_cameras(distance: float):
    """Six cameras on the +-x, +-y, +-z axes looking at the origin."""
    c2ws = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            position = np.zeros(3)
            position[axis] = sign * distance
            up = (0.0, 1.0, 0.0) if axis == 2 else (0.0, 0.0, 1.0)
            c2ws.append(look_at_c2w(position, up=up)[:3])
    return torch.tensor(np.stack(c2ws), dtype=torch.float32)


def _c2w44(c2w: torch.Tensor) -> np.ndarray:
    return np.vstack([c2w.numpy(), [0.0, 0.0, 0.0, 1.0]])


def test_visual_hull_of_a_sphere_from_six_axis_cameras():
    """Far, narrow cameras (near-orthographic): the hull's box is the sphere's bounding box."""
    centre, radius = np.array([0.25, -0.15, 0.1]), 0.4
    distance, resolution = 20.0, 128
    focal = 0.5 * resolution / (1.25 / distance)  # the image covers +-1.25 at the origin
    c2ws = _axis_cameras(distance)
    masks = [
        torch.from_numpy(render_sphere(_c2w44(c2w), focal, resolution, centre, radius, supersample=1)[1] >= 0.5)
        for c2w in c2ws
    ]
    intrinsics = torch.tensor([[focal, focal, resolution / 2, resolution / 2]] * 6)
    aabb = torch.tensor([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])
    occupancy = pb.visual_hull(aabb, 64, c2ws, intrinsics, masks)
    box = pb.occupancy_bounds(occupancy, aabb)
    truth = torch.tensor(np.stack([centre - radius, centre + radius]), dtype=torch.float32)
    assert box is not None
    assert torch.all(box[0] <= truth[0] + 1e-6) and torch.all(box[1] >= truth[1] - 1e-6)  # conservative
    assert torch.all((box - truth).abs() <= 0.1)  # and tight: ~1 voxel (0.03) + 1-2 px (0.02 each)
    # the occupied voxel count is about the sphere's volume (the 6-view hull is a bit bigger)
    voxel = (2.0 / 64) ** 3
    assert 1.0 <= float(occupancy.sum()) * voxel / (4 / 3 * math.pi * radius**3) < 2.0


def test_hull_needs_enough_views_and_every_silhouette():
    aabb = torch.tensor([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]])
    c2ws = _axis_cameras(20.0)[:2]  # +x and -x only
    focal, resolution = 0.5 * 64 / (1.25 / 20.0), 64
    full = torch.ones(resolution, resolution, dtype=torch.bool)
    empty = torch.zeros(resolution, resolution, dtype=torch.bool)
    intrinsics = torch.tensor([[focal, focal, 32.0, 32.0]] * 2)
    assert pb.visual_hull(aabb, 8, c2ws, intrinsics, [full, full]).all()
    assert not pb.visual_hull(aabb, 8, c2ws, intrinsics, [full, empty]).any()
    assert pb.visual_hull(aabb, 8, c2ws, intrinsics, [full, empty], max_outside_fraction=0.5).all()
    assert not pb.visual_hull(aabb, 8, c2ws, intrinsics, [full, full], min_views=3).any()
    with pytest.raises(ValueError):
        pb.visual_hull(aabb, 8, c2ws, intrinsics, [full])


def test_box_helpers():
    occupancy = torch.zeros(4, 4, 4, dtype=torch.bool)
    assert pb.occupancy_bounds(occupancy, torch.tensor([[0.0] * 3, [4.0] * 3])) is None
    occupancy[1, 2, 3] = True
    occupancy[2, 2, 0] = True
    box = pb.occupancy_bounds(occupancy, torch.tensor([[0.0] * 3, [4.0] * 3]))
    torch.testing.assert_close(box, torch.tensor([[1.0, 2.0, 0.0], [3.0, 3.0, 4.0]]))
    grown = pb.expand_box(box, 0.1, clip_to=torch.tensor([[0.0] * 3, [3.1] * 3]))
    torch.testing.assert_close(grown, torch.tensor([[0.8, 1.9, 0.0], [3.1, 3.1, 3.1]]))
    rng = np.random.default_rng(0)
    points = torch.from_numpy(rng.uniform(-1, 1, size=(10_000, 3)).astype(np.float32))
    points[:50] = 100.0  # 0.5% outliers do not move the 1-99 percentile box
    bounds = pb.percentile_bounds(points)
    assert torch.all((bounds - torch.tensor([[-0.98] * 3, [0.98] * 3])).abs() < 0.03)
    origins = torch.tensor([[0.0, 0.0, 2.0], [0.0, 0.0, 4.0], [0.0, 0.0, 6.0]])
    assert pb.pixel_footprint(origins, torch.tensor([100.0, 100.0, 200.0]), torch.zeros(3)) == pytest.approx(0.03)


def _inside(points: torch.Tensor, aabb: torch.Tensor) -> torch.Tensor:
    return torch.all((points >= aabb[0]) & (points <= aabb[1]), dim=-1)


def _box_volume_fraction(box: torch.Tensor, scene: torch.Tensor) -> float:
    return float(torch.prod(box[1] - box[0]) / torch.prod(scene[1] - scene[0]))


@pytest.mark.parametrize("fixture", ["rgba_sphere_dm", "masked_sphere_dm"])
def test_masks_visual_hull_box_contains_the_object(fixture, request):
    dm = request.getfixturevalue(fixture)
    meta = dm.scene_model
    assert meta.plant_box_source == "masks" and meta.has_masks is True
    assert dm.train_dataset.metadata["scene_model"] is meta and dm.eval_dataset.metadata["scene_model"] is meta
    box = meta.plant_scene_box().aabb
    surface = to_normalised_frame(sphere_surface_points(), dm.train_dataparser_outputs)
    assert _inside(surface, box).float().mean() > 0.99
    scene = dm.train_dataset.scene_box.aabb
    assert _box_volume_fraction(box, scene) < 0.05
    # not much bigger than the sphere's own box (16 views of 32 px: a loose but bounded hull)
    radius = SPHERE_RADIUS * dm.train_dataparser_outputs.dataparser_scale
    assert torch.all(box[1] - box[0] < 2 * radius * 1.6)
    # footprint: median camera distance to the box centre over fx
    cameras = dm.train_dataset.cameras
    distances = torch.linalg.norm(cameras.camera_to_worlds[:, :3, 3] - box.mean(0), dim=-1)
    assert meta.pixel_footprint == pytest.approx(float(torch.median(distances / cameras.fx[:, 0])), rel=1e-5)
    assert meta.pixel_footprint == pytest.approx(float(distances.median() / cameras.fx[0, 0]), rel=0.2)


def test_sfm_points_box_when_there_are_no_masks(rgb_sphere_scene_with_ply):
    dm = build_datamanager(rgb_sphere_scene_with_ply, load_3D_points=True)
    meta = dm.scene_model
    assert meta.has_masks is False and meta.plant_box_source == "sfm"
    box = meta.plant_scene_box().aabb
    centre = to_normalised_frame(SPHERE_CENTRE[None], dm.train_dataparser_outputs)[0]
    radius = SPHERE_RADIUS * dm.train_dataparser_outputs.dataparser_scale
    # the 1% far outliers are ignored: the box is the sphere's +- the 5% margin, less the percentile trim
    assert torch.all((box[0] - (centre - radius)).abs() < 0.2 * radius)
    assert torch.all((box[1] - (centre + radius)).abs() < 0.2 * radius)
    _, batch = dm.next_train(0)
    assert "mask" not in batch and batch["image"].shape[1] == 3


def test_no_box_without_masks_or_points(rgb_sphere_scene_with_ply):
    dm = build_datamanager(rgb_sphere_scene_with_ply)  # points not loaded
    meta = dm.scene_model
    assert meta.plant_box is None and meta.plant_box_source == "none"
    assert "no masks" in meta.reason and "no SfM points" in meta.reason
    scene_centre = dm.train_dataset.scene_box.aabb.mean(0)
    cameras = dm.train_dataset.cameras
    expected = torch.median(torch.linalg.norm(cameras.camera_to_worlds[:, :3, 3] - scene_centre, dim=-1) / cameras.fx[:, 0])
    assert meta.pixel_footprint == pytest.approx(float(expected), rel=1e-5)
    with pytest.raises(InputError, match="plant_box_source=masks"):
        build_datamanager(rgb_sphere_scene_with_ply, plant_box_source="masks")


def test_explicit_sfm_source_overrides_masks(masked_sphere_scene):
    with pytest.raises(InputError, match="no SfM points"):
        build_datamanager(masked_sphere_scene, plant_box_source="sfm")


def test_lego_hull_box_is_small_and_every_object_ray_crosses_it(lego32_scene):
    dm = build_datamanager(lego32_scene)
    meta = dm.scene_model
    assert meta.plant_box_source == "masks"
    box = meta.plant_scene_box().aabb
    assert _box_volume_fraction(box, dm.train_dataset.scene_box.aabb) < 0.1
    dm.train_pixel_sampler.num_rays_per_batch = 4096
    try:
        rays, batch = dm.next_train(0)
    finally:
        dm.train_pixel_sampler.num_rays_per_batch = dm.config.train_num_rays_per_batch
    on_object = batch["mask"][:, 0].bool() & (batch["scale"] == 1)
    origins, directions = rays.origins[on_object], rays.directions[on_object]
    safe = torch.where(directions.abs() > 1e-9, directions, torch.full_like(directions, 1e-9))
    t0, t1 = (box[0] - origins) / safe, (box[1] - origins) / safe
    t_near = torch.minimum(t0, t1).max(dim=-1).values
    t_far = torch.maximum(t0, t1).min(dim=-1).values
    assert on_object.sum() > 50
    assert torch.all(t_far >= torch.clamp(t_near, min=0.0))


def test_synthetic_tomato_plant_inside_its_hull_box(tmp_path):
    """The synth engineer's procedural plant (thin stems, leaves, fruit): every true surface point is in the box."""
    from tomato_nerf.synth.scene import make_scene
    from tomato_nerf.synth.surface_points import read_ply

    info = make_scene(tmp_path / "plant", views=16, res=32, gt_points=3000, supersample=1)
    dm = build_datamanager(info.path)
    meta = dm.scene_model
    assert meta.plant_box_source == "masks"
    box = meta.plant_scene_box().aabb
    points = to_normalised_frame(read_ply(info.gt_points).points, dm.train_dataparser_outputs)
    assert _inside(points, box).float().mean() > 0.995
    tight = torch.stack([points.min(0).values, points.max(0).values])
    # at most ~1.5 x the plant's own box per axis (32 px masks, conservative dilation, 5% margin)
    assert torch.all((box[1] - box[0]) < 1.5 * (tight[1] - tight[0]))
    assert _box_volume_fraction(box, dm.train_dataset.scene_box.aabb) < 0.1


def test_the_stored_scene_model_is_what_eval_and_export_get_without_any_training_image(tmp_path):
    """The scene model is decided once (as ns-train's save_config does) and read back from the config.

    Catches a data manager that re-derives the box outside training (it would need the masks and images,
    deleted here, and in inference mode would see full-size images: another footprint, another network)."""
    import shutil

    from PIL import Image

    from nerfstudio.data.dataparsers.nerfstudio_dataparser import NerfstudioDataParserConfig
    from tests.data.data_scene_factory import make_sphere_scene
    from tomato_nerf.data.multiscale_datamanager import TomatoDataManagerConfig, store_scene_model

    scene = make_sphere_scene(tmp_path / "scene", resolution=32, views=(8, 1, 1), mode="rgba")
    (scene / "images_2").mkdir()
    for path in (scene / "images").iterdir():
        Image.open(path).resize((16, 16), Image.BOX).save(scene / "images_2" / path.name)
    config = TomatoDataManagerConfig(data=scene, dataparser=NerfstudioDataParserConfig(downscale_factor=2))
    stored = store_scene_model(config)
    trained = config.setup(device="cpu", test_mode="val")
    assert trained.scene_model is stored and stored.plant_box_source == "masks"
    # the box and footprint training used are those of the 16 px images it trained on
    cameras = trained.train_dataset.cameras
    assert int(cameras.width[0]) == 16
    for folder in ("images", "images_2"):
        shutil.rmtree(scene / folder)
    for test_mode in ("test", "inference"):
        later = config.setup(device="cpu", test_mode=test_mode)
        assert later.scene_model == stored
        assert later.train_dataset.metadata["scene_model"] == stored
        if test_mode == "test":  # ns-export's mode: it draws training rays, and needs no colours
            rays, batch = later.next_train(0)
            assert len(rays) == config.train_num_rays_per_batch and "image" not in batch
