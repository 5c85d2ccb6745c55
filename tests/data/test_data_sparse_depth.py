"""SfM sparse depth in TomatoDataManager: files -> depth rays that land on the known points, batch keys, the
``has_sfm_depth`` switch, the model's depth term going down, and bad files stopping with one InputError.

The scene is the tiny synthetic plant (tests/conftest.py) with sparse depth written here from its true depth maps
(uint16 mm z-depth at pixel centres), in process-data's format: rows (u, v, z, error) at sub-pixel (u, v), so the
3D point of each row is known independently of the data manager (back-projected with the transforms.json camera).
"""

from __future__ import annotations

import copy
import json
import shutil
import warnings
from pathlib import Path
from typing import Dict

import cv2
import numpy as np
import pytest
import torch

from tests.data.conftest import build_datamanager
from tests.data.data_scene_factory import to_normalised_frame
from tests.models.model_training import descend_on_term
from tomato_nerf.errors import InputError

ROWS_PER_FRAME = 24
DEPTH_RAYS = 48
PIXEL_RAYS = 96


def _backproject(meta: Dict, frame: Dict, rows: np.ndarray) -> np.ndarray:
    """World points of (u, v, z) rows: OpenCV ray ((u - cx) / fx, (v - cy) / fy, 1) z, in OpenGL camera axes."""
    fx, fy, cx, cy = (float(frame.get(key, meta[key])) for key in ("fl_x", "fl_y", "cx", "cy"))
    u, v, z = rows[:, 0].astype(np.float64), rows[:, 1].astype(np.float64), rows[:, 2].astype(np.float64)
    camera = np.stack([(u - cx) / fx * z, -(v - cy) / fy * z, -z], axis=-1)
    c2w = np.asarray(frame["transform_matrix"], dtype=np.float64)
    return camera @ c2w[:3, :3].T + c2w[:3, 3]


def _write_sparse_depth(scene: Path, seed: int = 0) -> Dict[str, np.ndarray]:
    """Adds sparse_depth/*.npy (plant pixels of the depth maps, jittered within their pixel) to every frame;
    returns {image file name: the rows' world points}."""
    rng = np.random.default_rng(seed)
    meta = json.loads((scene / "transforms.json").read_text())
    (scene / "sparse_depth").mkdir()
    points: Dict[str, np.ndarray] = {}
    for frame in meta["frames"]:
        depth_mm = cv2.imread(str(scene / frame["depth_file_path"]), cv2.IMREAD_UNCHANGED)
        rows_i, cols_j = np.nonzero(depth_mm > 0)
        pick = rng.choice(len(rows_i), size=ROWS_PER_FRAME, replace=False)
        i, j = rows_i[pick], cols_j[pick]
        u = j + 0.5 + rng.uniform(-0.3, 0.3, ROWS_PER_FRAME)  # the depth map is exact at the centre only,
        v = i + 0.5 + rng.uniform(-0.3, 0.3, ROWS_PER_FRAME)  # but the row's 3D point is what we back-project
        z = depth_mm[i, j].astype(np.float64) * 1e-3
        rows = np.stack([u, v, z, rng.uniform(0.1, 1.5, ROWS_PER_FRAME)], axis=-1).astype(np.float32)
        name = Path(frame["file_path"]).name
        relative = f"sparse_depth/{Path(name).stem}.npy"
        np.save(scene / relative, rows)
        frame["sparse_depth_path"] = relative
        points[name] = _backproject(meta, frame, rows)
    (scene / "transforms.json").write_text(json.dumps(meta, indent=1))
    return points


def _linked_copy(scene: Path, out: Path) -> Path:
    """Same images/masks/depth (linked), own transforms.json and sparse_depth/."""
    out.mkdir(parents=True)
    for sub in ("images", "masks", "depth"):
        (out / sub).symlink_to((scene / sub).resolve(), target_is_directory=True)
    shutil.copy(scene / "transforms.json", out / "transforms.json")
    return out


@pytest.fixture(scope="module")
def depth_scene(tiny_plant_scene, tmp_path_factory):
    scene = _linked_copy(tiny_plant_scene, tmp_path_factory.mktemp("sparse_depth") / "scene")
    return scene, _write_sparse_depth(scene)


def _dm(scene: Path, **overrides):
    overrides.setdefault("train_num_rays_per_batch", PIXEL_RAYS)
    overrides.setdefault("sfm_depth_rays_per_batch", DEPTH_RAYS)
    return build_datamanager(scene, **overrides)


@pytest.fixture(scope="module")
def depth_dm(depth_scene):
    return _dm(depth_scene[0])


def _expected_points(dm, points: Dict[str, np.ndarray]) -> torch.Tensor:
    """The known points of the training frames in the data manager's order, in the dataparser's frame."""
    names = [Path(f).name for f in dm.train_dataparser_outputs.image_filenames]
    return to_normalised_frame(np.concatenate([points[name] for name in names]), dm.train_dataparser_outputs)


@pytest.mark.parametrize("res_scale", [1.0, 0.5])
def test_depth_rays_marched_to_the_target_land_on_the_known_points(depth_scene, depth_dm, res_scale):
    scene, points = depth_scene
    dm = depth_dm if res_scale == 1.0 else _dm(scene, camera_res_scale_factor=res_scale)
    assert dm.train_dataset.cameras.width[0, 0] == round(32 * res_scale)
    sampler = dm.train_sparse_depth
    expected = _expected_points(dm, points)
    # only the training frames' files are read (the eval frames have files too), every row kept (all on the plant)
    assert len(sampler) == len(dm.train_dataset) * ROWS_PER_FRAME == len(expected)
    assert len(dm.train_dataset) < len(points)
    scale = float(dm.train_dataparser_outputs.dataparser_scale)
    assert scale != pytest.approx(1.0)  # the target must be scaled: a missed factor would show
    landed = sampler.points()
    error = (landed - expected).norm(dim=-1)
    assert float(error.max()) < 1e-4 * float(expected.norm(dim=-1).max()), float(error.max())
    # the rays are unit-direction rays through the training cameras' centres
    bundle, target = sampler.rays(torch.arange(len(sampler)))
    torch.testing.assert_close(bundle.directions.norm(dim=-1), torch.ones(len(sampler)))
    origins = dm.train_dataset.cameras.camera_to_worlds[sampler.observations.image_indices, :3, 3]
    torch.testing.assert_close(bundle.origins, origins)
    assert bool((target > 0).all())
    # full-resolution footprints: the pixel area of the scale-1 pixel ray through the same pixel
    obs = sampler.observations
    block = dm.scales.index(1) * len(dm.train_dataset) + obs.image_indices
    pixel_rays = dm.train_ray_generator(torch.stack([block, obs.coords[:, 0].long(), obs.coords[:, 1].long()], dim=-1))
    torch.testing.assert_close(bundle.pixel_area, pixel_rays.pixel_area, rtol=0.05, atol=0.0)


def test_next_train_carries_the_depth_rays_as_their_own_batch_entry(depth_scene, depth_dm):
    """The pixel rays stay N long and the depth rays travel beside them (catches depth rays appended to the
    pixel rays again, or targets that do not match their rays)."""
    _, points = depth_scene
    dm = depth_dm
    assert dm.scene_model.has_sfm_depth and dm.scene_model.sfm_depth_observations == len(dm.train_sparse_depth)
    ray_bundle, batch = dm.next_train(0)
    assert ray_bundle.shape == (PIXEL_RAYS,)
    assert set(batch) == {"image", "mask", "loss_weight", "scale", "indices", "sfm_depth_rays", "sfm_depth"}
    for key in ("image", "mask", "loss_weight", "scale", "indices"):
        assert batch[key].shape[0] == PIXEL_RAYS, key
    depth_rays = batch["sfm_depth_rays"]
    assert depth_rays.shape == (DEPTH_RAYS,) and batch["sfm_depth"].shape == (DEPTH_RAYS, 1)
    # each depth ray, marched to its target, is one of the known points
    landed = depth_rays.origins + batch["sfm_depth"] * depth_rays.directions
    expected = _expected_points(dm, points)
    nearest = torch.cdist(landed.double(), expected.double()).min(dim=1).values
    assert float(nearest.max()) < 1e-4 * float(expected.norm(dim=-1).max())


def test_has_sfm_depth_only_with_files_and_a_positive_flag(depth_scene, tiny_plant_scene):
    off = _dm(depth_scene[0], sfm_depth_rays_per_batch=0)
    assert off.scene_model.has_sfm_depth is False and off.train_sparse_depth is None
    ray_bundle, batch = off.next_train(0)
    assert ray_bundle.shape == (PIXEL_RAYS,) and "sfm_depth" not in batch
    no_files = _dm(tiny_plant_scene)
    assert no_files.scene_model.has_sfm_depth is False and no_files.train_sparse_depth is None
    assert "sfm_depth" not in no_files.next_train(0)[1]


def test_observations_outside_the_plant_box_are_dropped_unless_asked_to_keep_them(depth_scene, tmp_path):
    scene = _linked_copy(depth_scene[0], tmp_path / "scene")
    shutil.copytree(depth_scene[0] / "sparse_depth", scene / "sparse_depth")
    meta = json.loads((scene / "transforms.json").read_text())
    frame = next(f for f in meta["frames"] if f["file_path"] in set(meta["train_filenames"]))
    rows = np.load(scene / frame["sparse_depth_path"])
    far = np.array([[16.0, 16.0, 50.0, 0.5]], dtype=np.float32)  # 50 m behind the plant, in the middle of the image
    np.save(scene / frame["sparse_depth_path"], np.concatenate([rows, far]))
    count = len(json.loads((scene / "transforms.json").read_text())["train_filenames"]) * ROWS_PER_FRAME
    dropped = _dm(scene)
    assert dropped.scene_model.plant_box is not None and len(dropped.train_sparse_depth) == count
    kept = _dm(scene, sfm_depth_plant_box_only=False)
    assert len(kept.train_sparse_depth) == count + 1


def _pipeline(scene: Path):
    from nerfstudio.configs.method_configs import all_methods

    config = copy.deepcopy(all_methods["tomato-nerf-fast"])  # the registry's config is shared by other tests
    config.machine.device_type = "cpu"
    datamanager = config.pipeline.datamanager
    datamanager.data = scene
    datamanager.train_num_rays_per_batch = PIXEL_RAYS
    datamanager.sfm_depth_rays_per_batch = DEPTH_RAYS
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pipeline = config.pipeline.setup(device="cpu", test_mode="val")
    pipeline.train()
    return pipeline


def test_model_depth_loss_is_finite_and_goes_down(depth_scene):
    torch.manual_seed(0)
    pipeline = _pipeline(depth_scene[0])
    model = pipeline.model
    assert model.active_losses["sparse_depth"]
    _, losses, metrics = pipeline.get_train_loss_dict(step=0)
    assert "depth_loss" in losses and all(torch.isfinite(v) for v in losses.values()), losses
    assert torch.isfinite(metrics["psnr"])
    ray_bundle, batch = pipeline.datamanager.next_train(1)

    values = descend_on_term(model, ray_bundle, batch, "depth_loss", steps=6, lr=1e-2)
    assert np.isfinite(values).all() and values[0] > 0, values
    assert all(b < a for a, b in zip(values, values[1:])) and values[-1] < 0.9 * values[0], values  # measured 0.81x


def _scene_with_bad_file(depth_scene, tmp_path: Path, kind: str) -> Path:
    scene = _linked_copy(depth_scene[0], tmp_path / "scene")
    shutil.copytree(depth_scene[0] / "sparse_depth", scene / "sparse_depth")
    meta = json.loads((scene / "transforms.json").read_text())
    train = set(meta["train_filenames"])
    frame = next(f for f in meta["frames"] if f["file_path"] in train)
    target = scene / frame["sparse_depth_path"]
    if kind == "missing":
        frame["sparse_depth_path"] = "sparse_depth/not_there.npy"
        (scene / "transforms.json").write_text(json.dumps(meta))
        return scene / "sparse_depth" / "not_there.npy"
    if kind == "garbage":
        target.write_bytes(b"\x93NUMPY garbage, not an array")
    elif kind == "shape":
        np.save(target, np.ones((5, 3), dtype=np.float32))
    elif kind == "nan":
        np.save(target, np.array([[1.0, 2.0, np.nan, 0.5]], dtype=np.float32))
    elif kind == "outside":
        np.save(target, np.array([[320.0, 2.0, 1.0, 0.5]], dtype=np.float32))  # u beyond the 32 px image
    return target


@pytest.mark.parametrize("kind", ["missing", "garbage", "shape", "nan", "outside"])
def test_missing_or_corrupt_sparse_depth_file_is_an_input_error_naming_it(depth_scene, tmp_path, kind):
    bad = _scene_with_bad_file(depth_scene, tmp_path, kind)
    with pytest.raises(InputError) as raised:
        _dm(bad.parents[1])
    assert bad.name in str(raised.value) and raised.value.path == bad
