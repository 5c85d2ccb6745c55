"""process-data on rendered tomato views (no poses given) recovers the true camera poses.

The session's 32-view, 320 px orbit (tests/capture/conftest.py) goes through process-data twice: as an
image folder (exhaustive matching) and as an H.264 video of the frames, each kept 5 times (every 5th
frame, sequential matching). ~40-55 s per run on 2 busy cores with plain SIFT (affine SIFT: ~75 s). Poses are compared after a Umeyama similarity alignment of the camera centres.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy.spatial import cKDTree

from tests.capture.capture_scenes import encode_video, recovered_poses, score, true_poses
from tests.capture.capture_synthetic import mask_iou
from tests.capture.conftest import ORBIT_RES as RES
from tests.capture.conftest import ORBIT_VIEWS as VIEWS
from tomato_nerf.capture import masks as masks_lib
from tomato_nerf.capture import process
from tomato_nerf.capture.command import ImagesCommand, VideoCommand
from tomato_nerf.capture.sfm_steps import SfmOptions, loop_closure_pairs
from tomato_nerf.errors import InputError
from tomato_nerf.point_cloud_io import read_ply

EVERY = 5
SFM = SfmOptions(affine_features=False, num_threads=1)
"""Plain SIFT (as accurate here, 4x faster to extract) and one COLMAP thread: with a fixed seed the
run is then deterministic (measured: identical errors twice); with 2 threads, 1 of 3 video runs
converged to a 0.75 deg-tilted solution on this small (320 px) orbit."""

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def scene(orbit_scene) -> Path:
    return orbit_scene.path


@pytest.fixture(scope="module")
def orbit_radius(orbit_scene) -> float:
    return float(orbit_scene.orbit_radius)


@pytest.fixture(scope="module")
def images_output(scene: Path) -> Path:
    output = scene.parent / "from_images"
    summary = ImagesCommand(data=scene / "images", output_dir=output, sfm=SFM).run()
    assert summary.images_registered == VIEWS
    return output


@pytest.fixture(scope="module")
def video_output(scene: Path) -> Path:
    video = scene.parent / "orbit.mp4"
    assert encode_video(scene / "images", video, repeat=EVERY) == VIEWS * EVERY
    output = scene.parent / "from_video"
    VideoCommand(data=video, output_dir=output, every=EVERY, sfm=SFM).run()
    return output


def test_images_recover_the_true_poses(scene: Path, images_output: Path, orbit_radius: float):
    truth, recovered = true_poses(scene), recovered_poses(images_output)
    names = sorted(recovered)
    result = score(np.stack([recovered[n] for n in names]), np.stack([truth[n] for n in names]), len(truth), orbit_radius)
    print("images:", result)
    assert result["fraction_ok"] >= 0.9, result


def test_video_recovers_the_true_poses(scene: Path, video_output: Path, orbit_radius: float):
    truth, recovered = true_poses(scene), recovered_poses(video_output)
    keys = sorted(recovered, key=lambda key: int(key.split("#")[1]))
    assert all(int(key.split("#")[1]) % EVERY == 0 for key in keys)
    names = [f"frame_{int(key.split('#')[1]) // EVERY:05d}.png" for key in keys]
    result = score(np.stack([recovered[k] for k in keys]), np.stack([truth[n] for n in names]), len(truth), orbit_radius)
    print("video:", result)
    assert result["fraction_ok"] >= 0.9, result


def _mask_ious(scene: Path, output: Path, source_name) -> np.ndarray:
    """IoU of each written mask with the true mask of its source frame (plant + fruit + pot + soil)."""
    frames = json.loads((output / "process_data.json").read_text())["frames"]
    ious = []
    for name, source in sorted(frames.items()):
        truth = np.asarray(Image.open(scene / "masks" / source_name(source))) > 127
        ious.append(mask_iou(masks_lib.load_mask(output / "masks" / name), truth))
    return np.array(ious)


@pytest.mark.parametrize("kind", ["images", "video"])
def test_default_masks_match_the_true_masks(kind: str, scene: Path, request):
    """The default masks against the true masks. Before a background at infinity the sfm-colour candidate
    is kept (the geometry masks only when more consistent by 0.1): measured 2026-12-24, video (H.264) mean 0.928,
    min 0.919 (the geometry masks alone: 0.66 / 0.44 before the ground-plane test; 0.887 / 0.853 while the
    consistency score's grid was 80 voxels a side of a box grown with SIFT octave -2). Colour indices alone (plant) reach IoU ~0.3 here (they take the green hedge and miss the pot)."""
    output = request.getfixturevalue(f"{kind}_output")
    record = json.loads((output / "process_data.json").read_text())
    assert record["summary"]["mask_method"] == "sfm-colour"
    assert "geometry" in record["summary"]["mask_note"]  # both candidates were scored
    assert not any(p.name.startswith(".masks_") for p in output.iterdir())  # the other candidate's folder is gone
    video_name = lambda source: f"frame_{int(source.split('#')[1]) // EVERY:05d}.png"  # noqa: E731
    ious = _mask_ious(scene, output, video_name if kind == "video" else lambda source: source)
    print(kind, "mask IoU mean", ious.mean().round(4), "min", ious.min().round(4))
    assert len(ious) >= 0.9 * VIEWS and (ious > 0.9).mean() >= 0.9, ious.round(3)


def test_scene_layout_and_nerfstudio_loads_it(images_output: Path):
    from nerfstudio.data.dataparsers.nerfstudio_dataparser import NerfstudioDataParserConfig

    transforms = json.loads((images_output / "transforms.json").read_text())
    assert transforms["camera_model"] == "OPENCV" and transforms["ply_file_path"] == "sparse_pc.ply"
    assert (transforms["w"], transforms["h"]) == (RES, RES) and len(transforms["frames"]) == VIEWS
    assert [frame["file_path"] for frame in transforms["frames"]] == sorted(f"images/{name}" for name in _image_names(images_output))
    for frame in transforms["frames"]:
        name = Path(frame["file_path"]).name
        assert frame["mask_path"] == f"masks/{name}" and frame["sparse_depth_path"].startswith("sparse_depth/")
        for folder in ("images", "masks", "images_2", "masks_4", "images_8"):
            assert (images_output / folder / name).exists()
    assert Image.open(images_output / "images_2" / name).size == (RES // 2, RES // 2)
    with Image.open(images_output / "masks_preview.png") as preview:
        assert min(preview.size) >= RES // 4 and preview.getextrema() != ((0, 0), (0, 0), (0, 0))
    assert not list(images_output.parent.glob(".from_images.partial-*"))
    summary = json.loads((images_output / "process_data.json").read_text())["summary"]
    assert summary["frames_kept"] == summary["images_registered"] == VIEWS
    assert 0 < summary["mean_reprojection_error_px"] < 1.5 and summary["num_sparse_points"] > 500
    # the plant + pot box is 0.57 x 0.58 x 0.77 orbit radii; SfM units differ, the ratio does not
    extent = np.array(summary["points_extent"]) / summary["camera_orbit_radius"]
    assert ((0.4 < extent) & (extent < 1.0)).all(), extent
    from tomato_nerf.checks.scene_files import validate_scene

    validate_scene(images_output, splits=("train", "val"), check_points=True)  # what ns-train tomato-nerf checks first
    config = NerfstudioDataParserConfig(data=images_output, downscale_factor=2, load_3D_points=True)
    outputs = config.setup().get_dataparser_outputs("train")
    assert len(outputs.image_filenames) == len(outputs.mask_filenames) > 0.8 * VIEWS
    assert all(Path(p).exists() for p in outputs.mask_filenames)
    assert int(outputs.cameras.width[0]) == RES // 2
    assert outputs.metadata["points3D_xyz"].shape[0] > 500


def _image_names(output: Path) -> list:
    return sorted(path.name for path in (output / "images").iterdir())


def test_transforms_ply_and_colmap_model_hold_the_same_poses_and_points(images_output: Path):
    """transforms.json (written once, from the model in memory), sparse_pc.ply and colmap/sparse/0 agree: nerfstudio's
    colmap_to_json run on the written model gives the same frames, and the ply holds the model's points."""
    import pycolmap
    from nerfstudio.process_data.colmap_utils import colmap_to_json

    transforms = json.loads((images_output / "transforms.json").read_text())
    model_dir = images_output / "colmap" / "sparse" / "0"
    reference_dir = images_output.parent / "colmap_to_json"
    reference_dir.mkdir(exist_ok=True)
    colmap_to_json(recon_dir=model_dir, output_dir=reference_dir)
    reference = json.loads((reference_dir / "transforms.json").read_text())
    frames = {frame["file_path"]: frame["transform_matrix"] for frame in reference["frames"]}
    assert {frame["file_path"]: frame["transform_matrix"] for frame in transforms["frames"]} == frames
    for key in ("camera_model", "fl_x", "fl_y", "cx", "cy", "k1", "k2", "p1", "p2", "applied_transform"):
        assert transforms[key] == reference[key], key
    model = pycolmap.Reconstruction(str(model_dir))
    points = read_ply(images_output / "sparse_pc.ply").points
    summary = json.loads((images_output / "process_data.json").read_text())["summary"]
    assert len(points) == len(model.points3D) == summary["num_sparse_points"]
    xyz = np.array([point.xyz for point in model.points3D.values()])
    swapped = np.stack([xyz[:, 0], xyz[:, 2], -xyz[:, 1]], axis=1)  # applied_transform
    assert np.abs(np.sort(points, axis=0) - np.sort(swapped, axis=0)).max() < 1e-5 * np.abs(swapped).max()


def test_sparse_depth_back_projects_onto_the_sparse_points(images_output: Path):
    """u, v, depth of sparse_depth/*.npy, un-projected with transforms.json's camera, are SfM points."""
    transforms = json.loads((images_output / "transforms.json").read_text())
    points = read_ply(images_output / "sparse_pc.ply").points
    tree = cKDTree(points)
    extent = np.ptp(points, axis=0).max()
    fx, fy, cx, cy, k1 = (transforms[key] for key in ("fl_x", "fl_y", "cx", "cy", "k1"))
    for frame in transforms["frames"][::6]:
        rows = np.load(images_output / frame["sparse_depth_path"])
        assert rows.ndim == 2 and rows.shape[1] == 4 and len(rows) > 20
        u, v, depth, error = rows.T
        assert (depth > 0).all() and (error >= 0).all()
        x, y = _undistort((u - cx) / fx, (v - cy) / fy, k1)
        camera = np.stack([x * depth, -y * depth, -depth], axis=1)  # OpenGL camera axes
        c2w = np.array(frame["transform_matrix"])
        world = camera @ c2w[:3, :3].T + c2w[:3, 3]
        distance, _ = tree.query(world)
        assert np.median(distance) < 1e-3 * extent


def _undistort(xd: np.ndarray, yd: np.ndarray, k1: float):
    """Invert x_d = x (1 + k1 r^2) (SIMPLE_RADIAL / OPENCV with k1 only) by fixed-point iteration."""
    x, y = xd.copy(), yd.copy()
    for _ in range(20):
        radial = 1 + k1 * (x * x + y * y)
        x, y = xd / radial, yd / radial
    return x, y


def test_too_few_registered_images_is_an_input_error(tmp_path: Path):
    folder = tmp_path / "noise"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for i in range(8):
        Image.fromarray((rng.random((64, 64, 3)) * 255).astype(np.uint8)).save(folder / f"{i}.png")
    with pytest.raises(InputError, match=r"^.*noise: 0 of 8 images registered \(no two images share enough features\); the capture needs more overlap"):
        ImagesCommand(data=folder, output_dir=tmp_path / "out").run()
    assert not (tmp_path / "out").exists() and not list(tmp_path.glob(".out.*"))


def test_interrupted_run_leaves_no_scene(tmp_path: Path, monkeypatch, scene: Path):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(process, "run_sfm", interrupted)
    with pytest.raises(KeyboardInterrupt):
        ImagesCommand(data=scene / "images", output_dir=tmp_path / "out").run()
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_output_holding_another_scene_is_refused_before_any_work(tmp_path: Path, images_output: Path, scene: Path):
    video = tmp_path / "v.mp4"
    video.write_bytes(b"")
    before = {name: (images_output / name).read_bytes() for name in ("transforms.json", "process_data.json")}
    with pytest.raises(InputError, match="already holds a scene made from"):
        VideoCommand(data=video, output_dir=images_output).run()
    assert {name: (images_output / name).read_bytes() for name in before} == before  # the scene is left as it was


def test_loop_closure_pairs():
    names = [f"{i}" for i in range(30)]
    pairs = loop_closure_pairs(names, 3)
    assert len(pairs) == 9 and ("0", "29") in pairs and ("2", "27") in pairs
    assert loop_closure_pairs(names[:6], 3) == []


def test_cli_prints_one_line_and_exits_2(tmp_path: Path):
    result = subprocess.run(
        [sys.executable, "-m", "tomato_nerf.cli", "process-data", "video", "--data", str(tmp_path / "none.mp4"),
         "--output-dir", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=120,
    )
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [f"error: {tmp_path / 'none.mp4'}: video file does not exist -- check the path"]
