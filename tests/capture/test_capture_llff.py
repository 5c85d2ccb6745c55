"""LLFF import: fern's poses_bounds.npy -> transforms.json that nerfstudio loads, same cameras."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tomato_nerf.capture.command import LlffCommand
from tomato_nerf.capture.llff import read_poses_bounds
from tomato_nerf.errors import InputError
from tomato_nerf.point_cloud_io import read_ply

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
FERN = DATA / "fern"


@pytest.fixture(scope="module")
def fern_scene(tmp_path_factory) -> Path:
    if not (FERN / "poses_bounds.npy").exists():
        pytest.skip(f"the LLFF fern scene is not at {FERN}")
    output = tmp_path_factory.mktemp("fern") / "scene"
    LlffCommand(data=FERN, output_dir=output, downscale=8, scene=_scene_options()).run()
    return output


def _scene_options():
    from tomato_nerf.capture.process import SceneOptions

    return SceneOptions(mask_method="none", sparse_depth=False, pyramid=(2,))


def test_llff_camera_centres_and_axes_match_poses_bounds(fern_scene: Path):
    raw = np.load(FERN / "poses_bounds.npy")[:, :15].reshape(-1, 3, 5)
    transforms = json.loads((fern_scene / "transforms.json").read_text())
    c2w = np.array([frame["transform_matrix"] for frame in transforms["frames"]])
    assert c2w.shape == (len(raw), 4, 4)
    np.testing.assert_allclose(c2w[:, :3, 3], raw[:, :, 3], atol=1e-9)
    # OpenGL (right, up, back) = LLFF (right, -down, back)
    np.testing.assert_allclose(c2w[:, :3, 0], raw[:, :, 1], atol=1e-9)
    np.testing.assert_allclose(c2w[:, :3, 1], -raw[:, :, 0], atol=1e-9)
    np.testing.assert_allclose(c2w[:, :3, 2], raw[:, :, 2], atol=1e-9)
    assert np.allclose(np.linalg.det(c2w[:, :3, :3]), 1.0)
    height, width, focal = raw[0, :, 4]
    assert (transforms["w"], transforms["h"]) == (504, 378)
    assert transforms["fl_x"] == pytest.approx(focal * 504 / width)
    assert transforms["fl_y"] == pytest.approx(focal * 378 / height)


def _fern_sfm_points() -> np.ndarray:
    """fern's own COLMAP points (sparse/0/points3D.bin), read with nerfstudio's COLMAP reader."""
    from nerfstudio.data.utils.colmap_parsing_utils import read_points3D_binary

    return np.array([point.xyz for point in read_points3D_binary(FERN / "sparse" / "0" / "points3D.bin").values()])


def test_llff_sparse_points_project_into_the_views(fern_scene: Path):
    """The world frame is COLMAP's: fern's own SfM points, written unchanged (a count check would pass on a
    cloud that was moved, rescaled or filled with garbage), land inside (almost) every image."""
    transforms = json.loads((fern_scene / "transforms.json").read_text())
    points = read_ply(fern_scene / transforms["ply_file_path"]).points
    sfm = _fern_sfm_points()
    assert points.shape == sfm.shape
    np.testing.assert_allclose(np.sort(points, axis=0), np.sort(sfm, axis=0), atol=1e-5)
    inside = []
    for frame in transforms["frames"]:
        w2c = np.linalg.inv(np.array(frame["transform_matrix"]))
        cam = points @ w2c[:3, :3].T + w2c[:3, 3]
        z = -cam[:, 2]
        u = transforms["fl_x"] * cam[:, 0] / z + transforms["cx"]
        v = -transforms["fl_y"] * cam[:, 1] / z + transforms["cy"]
        inside.append(np.mean((z > 0) & (u >= 0) & (u < transforms["w"]) & (v >= 0) & (v < transforms["h"])))
    assert min(inside) > 0.9


def test_llff_output_loads_in_nerfstudio(fern_scene: Path):
    from nerfstudio.data.dataparsers.nerfstudio_dataparser import NerfstudioDataParserConfig

    for factor, size in ((1, (504, 378)), (2, (252, 189))):
        config = NerfstudioDataParserConfig(data=fern_scene, downscale_factor=factor, eval_mode="all", load_3D_points=True)
        outputs = config.setup().get_dataparser_outputs("train")
        assert len(outputs.image_filenames) == 20
        assert all(Path(name).exists() for name in outputs.image_filenames)
        assert (int(outputs.cameras.width[0]), int(outputs.cameras.height[0])) == size
        # the SfM points in nerfstudio's frame: its own transform and scale applied to fern's COLMAP points
        sfm = _fern_sfm_points()
        transform, scale = outputs.dataparser_transform.numpy(), float(outputs.dataparser_scale)
        expected = (sfm @ transform[:3, :3].T + transform[:3, 3]) * scale
        loaded = outputs.metadata["points3D_xyz"].numpy()
        np.testing.assert_allclose(np.sort(loaded, axis=0), np.sort(expected, axis=0), atol=1e-4)
    from PIL import Image

    assert Image.open(fern_scene / "images_2" / Path(outputs.image_filenames[0]).name).size == (252, 189)


def test_llff_poses_reader_rejects_bad_arrays(tmp_path: Path):
    np.save(tmp_path / "poses_bounds.npy", np.zeros((4, 15)))
    with pytest.raises(InputError, match=r"expected \(N, 17\)"):
        read_poses_bounds(tmp_path / "poses_bounds.npy")
    with pytest.raises(InputError, match="not found"):
        read_poses_bounds(tmp_path / "missing.npy")


def test_llff_bad_inputs(tmp_path: Path):
    scene = tmp_path / "llff"
    (scene / "images_4").mkdir(parents=True)
    poses = np.zeros((3, 17))
    poses[:, :15] = np.concatenate([np.eye(3), np.zeros((3, 1)), [[30], [40], [50]]], 1).reshape(-1)
    np.save(scene / "poses_bounds.npy", poses)
    from PIL import Image

    for i in range(2):
        Image.new("RGB", (10, 8)).save(scene / "images_4" / f"{i}.png")
    with pytest.raises(InputError, match="2 images but poses_bounds.npy has 3 poses"):
        LlffCommand(data=scene, output_dir=tmp_path / "out").run()
    with pytest.raises(InputError, match="has no images_2/"):
        LlffCommand(data=scene, output_dir=tmp_path / "out", downscale=2).run()
    assert not (tmp_path / "out").exists()
    assert not list(tmp_path.glob(".out.partial-*"))
