"""Bad input -> InputError; readers for each supported format; the coloured PLY round-trips."""

from __future__ import annotations

import numpy as np
import pytest

from tests.geometry.conftest import write_ply
from tomato_nerf.errors import InputError
from tomato_nerf.geometry.compare import CompareOptions, compare_clouds
from tomato_nerf.geometry.compare_files import compare_files
from tomato_nerf.geometry.io import read_points, write_error_ply


@pytest.fixture()
def good_ply(tmp_path, tomato_cloud):
    path = tmp_path / "good.ply"
    write_ply(path, tomato_cloud[:2000])
    return path


def test_missing_file(tmp_path, good_ply):
    with pytest.raises(InputError, match="does not exist"):
        compare_files(tmp_path / "nope.ply", good_ply)


def test_unsupported_extension(tmp_path, good_ply):
    path = tmp_path / "cloud.obj"
    path.write_text("v 0 0 0\n")
    with pytest.raises(InputError, match="unsupported"):
        compare_files(good_ply, path)


def test_empty_cloud(tmp_path, good_ply):
    path = tmp_path / "empty.ply"
    write_ply(path, np.zeros((0, 3)))
    with pytest.raises(InputError, match="no points"):
        compare_files(path, good_ply)


def test_garbage_file_with_a_cloud_extension(tmp_path, good_ply):
    path = tmp_path / "garbage.ply"
    path.write_bytes(b"this is not a ply file\x00\x01")
    with pytest.raises(InputError, match="no points"):
        compare_files(good_ply, path)


def test_nan_points_in_a_file(tmp_path, good_ply, tomato_cloud):
    points = tomato_cloud[:500].copy()
    points[[3, 7]] = np.nan
    path = tmp_path / "nan.ply"
    write_ply(path, points)
    with pytest.raises(InputError, match="2 of 500 points with NaN"):
        compare_files(path, good_ply)


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((0, 3)), "no points"),
        (np.array([[0.0, np.inf, 0.0], [1.0, 1.0, 1.0]]), "NaN or infinite"),
        (np.zeros((10, 2)), r"\(N, 3\)"),
    ],
)
def test_bad_arrays(bad, match, tomato_cloud):
    with pytest.raises(InputError, match=match):
        compare_clouds(bad, tomato_cloud)
    with pytest.raises(InputError, match=match):
        compare_clouds(tomato_cloud, bad)


def test_degenerate_reference(tomato_cloud):
    with pytest.raises(InputError, match="zero extent"):
        compare_clouds(tomato_cloud, np.ones((100, 3)), CompareOptions(sor_neighbors=0))


@pytest.mark.parametrize(
    "options, match",
    [
        (dict(thresholds_mm=(5.0,)), "needs metric"),
        (dict(scale=-1.0), "--scale"),
        (dict(thresholds=(0.0,)), "positive"),
        (dict(crop_min=(0.0, 0.0, 0.0), crop_max=(1.0, -1.0, 1.0)), "crop box is empty"),
        (dict(crop_min=(10.0, 10.0, 10.0)), "inside the crop box"),
    ],
)
def test_bad_options(options, match, tomato_cloud):
    with pytest.raises(InputError, match=match):
        compare_clouds(tomato_cloud, tomato_cloud, CompareOptions(**options))


def test_crop_box_restricts_both_clouds(tomato_cloud):
    result = compare_clouds(tomato_cloud, tomato_cloud, CompareOptions(crop_max=(np.inf, np.inf, 0.0), sor_neighbors=0))
    expected = int(np.sum(tomato_cloud[:, 2] <= 0.0))
    assert result.point_counts["pred_after_crop"] == result.point_counts["ref_after_crop"] == expected
    assert result.pred_points[:, 2].max() <= 0.0


@pytest.mark.parametrize("suffix", [".ply", ".pcd", ".xyz"])
def test_reads_supported_formats(tmp_path, suffix, tomato_cloud):
    import open3d as o3d

    path = tmp_path / f"cloud{suffix}"
    o3d.io.write_point_cloud(str(path), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(tomato_cloud[:1000])))
    assert np.allclose(read_points(path), tomato_cloud[:1000], atol=1e-5)


def test_error_ply_round_trip(tmp_path, tomato_cloud):
    import open3d as o3d

    points = tomato_cloud[:300]
    distances = np.linspace(0.0, 1.0, len(points))
    colours = np.tile([0.0, 1.0, 0.5], (len(points), 1))
    path = tmp_path / "err.ply"
    write_error_ply(path, points, colours, distances)
    cloud = o3d.io.read_point_cloud(str(path))
    assert np.allclose(np.asarray(cloud.points), points, atol=1e-6)
    assert np.allclose(np.asarray(cloud.colors), np.round(colours * 255) / 255, atol=1e-6)
    header = path.read_bytes()[:400].decode("ascii", "replace")
    assert "property float scalar_C2C_distance" in header
