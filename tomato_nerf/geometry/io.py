"""Read point clouds (PLY / PCD / XYZ via open3d), validate them, write an error-coloured PLY."""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Union

import numpy as np
from jaxtyping import Float

from tomato_nerf.errors import InputError

#: Extensions open3d reads as point clouds (``.ply`` may also hold a mesh: its vertices are used), and
#: ``.bin`` for a COLMAP ``points3D.bin`` (sparse model).
SUPPORTED_EXTENSIONS = (".ply", ".pcd", ".xyz", ".xyzn", ".xyzrgb", ".pts", ".bin")


def validate_points(points: np.ndarray, name: str, path: Optional[Union[str, Path]] = None) -> Float[np.ndarray, "n 3"]:
    """Check an ``(N, 3)`` array: at least one point, all finite. Returns it as float64."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"{name} must be an (N, 3) array of points, got shape {points.shape}", path=path)
    if len(points) == 0:
        raise InputError(f"{name} has no points", path=path, fix="export a non-empty point cloud")
    bad = ~np.isfinite(points).all(axis=1)
    if bad.any():
        raise InputError(
            f"{name} has {int(bad.sum())} of {len(points)} points with NaN or infinite coordinates",
            path=path,
            fix="remove them (e.g. CloudCompare 'Edit > Remove NaN', open3d remove_non_finite_points)",
        )
    return points


def read_points(path: Union[str, Path], name: str = "point cloud") -> Float[np.ndarray, "n 3"]:
    """Read the XYZ coordinates of a point cloud file; raise :class:`InputError` on anything unusable."""
    import open3d as o3d

    path = Path(path)
    if not path.exists():
        raise InputError(f"{name} file does not exist", path=path)
    if not path.is_file():
        raise InputError(f"{name} path is not a file", path=path)
    if path.suffix.lower() not in SUPPORTED_EXTENSIONS:
        raise InputError(
            f"unsupported {name} file type '{path.suffix}'",
            path=path,
            fix=f"give one of {', '.join(SUPPORTED_EXTENSIONS)}",
        )
    if path.suffix.lower() == ".bin":
        return validate_points(read_colmap_points3d_bin(path), name, path=path)
    # Keep NaN/inf points so that validation can report them instead of silently dropping them.
    cloud = o3d.io.read_point_cloud(str(path), remove_nan_points=False, remove_infinite_points=False)
    points = np.asarray(cloud.points)
    if len(points) == 0 and path.suffix.lower() == ".ply":
        mesh = o3d.io.read_triangle_mesh(str(path))  # a mesh PLY: compare its vertices
        points = np.asarray(mesh.vertices)
    if len(points) == 0:
        raise InputError(
            f"{name} has no points (empty, or not a readable {path.suffix} file)",
            path=path,
            fix="check that the file is a non-empty point cloud",
        )
    return validate_points(points, name, path=path)


def read_colmap_points3d_bin(path: Union[str, Path]) -> Float[np.ndarray, "n 3"]:
    """XYZ of a COLMAP sparse model's ``points3D.bin`` (pycolmap needs the whole model; this needs one file).

    Layout (COLMAP docs, "Output format"): uint64 count, then per point uint64 id, 3 x float64 xyz,
    3 x uint8 rgb, float64 error, uint64 track length L, L x (int32 image id, int32 point2D index); little-endian.
    """
    path = Path(path)
    data = path.read_bytes()
    head = np.dtype([("id", "<u8"), ("xyz", "<f8", 3), ("rgb", "u1", 3), ("error", "<f8"), ("track", "<u8")])
    try:
        (count,) = np.frombuffer(data, "<u8", count=1)
        points, offset = np.empty((int(count), 3)), 8
        for i in range(int(count)):
            record = np.frombuffer(data, head, count=1, offset=offset)[0]
            points[i] = record["xyz"]
            offset += head.itemsize + 8 * int(record["track"])
    except (ValueError, MemoryError):
        raise InputError("not a COLMAP points3D.bin file (truncated or another format)", path=path) from None
    if offset != len(data):
        raise InputError("not a COLMAP points3D.bin file (size does not match its point records)", path=path)
    return points


def write_error_ply(
    path: Union[str, Path],
    points: Float[np.ndarray, "n 3"],
    colors: Float[np.ndarray, "n 3"],
    distances: Float[np.ndarray, " n"],
    scalar_name: str = "scalar_C2C_distance",
) -> None:
    """Binary little-endian PLY: float xyz, uchar RGB and the distance as a scalar field.

    CloudCompare imports ``scalar_*`` vertex properties as scalar fields; MeshLab and open3d read the colours.
    """
    n = len(points)
    rgb = np.clip(np.round(np.asarray(colors) * 255.0), 0, 255).astype(np.uint8)
    record = np.empty(
        n,
        dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1"), (scalar_name, "<f4")],
    )
    record["x"], record["y"], record["z"] = (np.asarray(points, dtype=np.float32)[:, i] for i in range(3))
    record["red"], record["green"], record["blue"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    record[scalar_name] = np.asarray(distances, dtype=np.float32)
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment tomato-nerf compare: prediction coloured by distance to reference\n"
        f"element vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        f"property float {scalar_name}\nend_header\n"
    )
    with open(path, "wb") as handle:
        handle.write(header.encode("ascii"))
        handle.write(record.tobytes())
