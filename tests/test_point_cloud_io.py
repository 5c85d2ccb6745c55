"""point_cloud_io: the one PLY writer / reader (open3d) and the COLMAP points3D.bin reader."""

import struct

import numpy as np
import pytest

from tomato_nerf.point_cloud_io import read_colmap_points3d, read_ply, read_xyz, write_ply


def test_ply_round_trip_keeps_every_attribute_and_its_type(tmp_path):
    rng = np.random.default_rng(0)
    points = rng.normal(size=(50, 3))
    normals = rng.normal(size=(50, 3)).astype(np.float32)
    colors = rng.random((50, 3))
    part = rng.integers(0, 6, 50).astype(np.uint8)
    instance = rng.integers(-1, 9, 50).astype(np.int32)
    path = tmp_path / "cloud.ply"
    write_ply(path, points, colors, normals=normals, part=part, instance=instance)
    header = path.read_bytes()[:600].split(b"end_header")[0].decode()
    for line in ("format binary_little_endian", "property float x", "property uchar red", "property uchar part",
                 "property int instance", "property float nx"):
        assert line in header
    cloud = read_ply(path)
    np.testing.assert_allclose(cloud.points, points.astype(np.float32))
    np.testing.assert_array_equal(cloud.colors, np.round(colors * 255).astype(np.uint8))
    np.testing.assert_array_equal(cloud.attributes["normals"], normals)
    np.testing.assert_array_equal(cloud.attributes["part"], part)
    np.testing.assert_array_equal(cloud.attributes["instance"], instance)
    assert cloud.attributes["instance"].dtype == np.int32
    np.testing.assert_allclose(read_xyz(path), points.astype(np.float32))
    # numpy's own memory, not views of open3d's tensors: those outliving the cloud made `tomato-nerf traits RUN`
    # exit with status 1 (open3d's leak report at exit) once a nerfstudio pipeline was loaded beside them
    for array in (cloud.points, cloud.colors, *cloud.attributes.values()):
        owner = array if array.base is None else array.base
        assert isinstance(owner, np.ndarray) and owner.flags.owndata


def test_reads_nerfstudio_ascii_sparse_pc(tmp_path):
    path = tmp_path / "sparse_pc.ply"
    path.write_text(
        "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n"
        "property uint8 red\nproperty uint8 green\nproperty uint8 blue\nend_header\n0.5 0 -1 255 0 0\n1 2 3 0 10 20\n"
    )
    cloud = read_ply(path)
    np.testing.assert_allclose(cloud.points, [[0.5, 0, -1], [1, 2, 3]])
    np.testing.assert_array_equal(cloud.colors, [[255, 0, 0], [0, 10, 20]])


def test_empty_and_unreadable(tmp_path):
    with pytest.raises(ValueError, match="at least one point"):
        write_ply(tmp_path / "e.ply", np.zeros((0, 3)))
    garbage = tmp_path / "g.ply"
    garbage.write_bytes(b"not a ply\x00")
    with pytest.raises(ValueError, match="not a readable PLY"):
        read_ply(garbage)
    assert read_xyz(garbage).shape == (0, 3)


def _points3d_bin(records):
    data = struct.pack("<Q", len(records))
    for i, (xyz, rgb, track) in enumerate(records):
        data += struct.pack("<QdddBBBd", i + 1, *xyz, *rgb, 0.5) + struct.pack("<Q", len(track))
        data += b"".join(struct.pack("<ii", image, point) for image, point in track)
    return data


def test_colmap_points3d(tmp_path):
    path = tmp_path / "points3D.bin"
    path.write_bytes(_points3d_bin([((1.0, 2.0, 3.0), (9, 8, 7), [(1, 0), (2, 5)]), ((-1.0, 0.0, 0.25), (0, 0, 255), [])]))
    xyz, rgb = read_colmap_points3d(path)
    np.testing.assert_array_equal(xyz, [[1, 2, 3], [-1, 0, 0.25]])
    np.testing.assert_array_equal(rgb, [[9, 8, 7], [0, 0, 255]])
    path.write_bytes(path.read_bytes() + b"\x00" * 8)
    with pytest.raises(ValueError, match="size does not match"):
        read_colmap_points3d(path)
    path.write_bytes(path.read_bytes()[:30])
    with pytest.raises(ValueError, match="truncated"):
        read_colmap_points3d(path)
