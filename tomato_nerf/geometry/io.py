"""Read the clouds given to ``compare`` (any format of :mod:`tomato_nerf.point_cloud_io`), validate them, write
the error-coloured PLY."""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Union

import numpy as np
from jaxtyping import Float

from tomato_nerf.errors import InputError
from tomato_nerf.point_cloud_io import read_colmap_points3d, read_xyz, write_ply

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
        try:
            points, _ = read_colmap_points3d(path)
        except ValueError as error:
            raise InputError(str(error).removeprefix(f"{path}: "), path=path) from None
        return validate_points(points, name, path=path)
    points = read_xyz(path)  # NaN / inf kept, so that validation reports them instead of silently dropping them
    if len(points) == 0:
        raise InputError(
            f"{name} has no points (empty, or not a readable {path.suffix} file)",
            path=path,
            fix="check that the file is a non-empty point cloud",
        )
    return validate_points(points, name, path=path)


def write_error_ply(
    path: Union[str, Path],
    points: Float[np.ndarray, "n 3"],
    colors: Float[np.ndarray, "n 3"],
    distances: Float[np.ndarray, " n"],
    scalar_name: str = "scalar_C2C_distance",
) -> None:
    """The prediction coloured by its error, with the distance as a float property ``scalar_name``.

    CloudCompare imports ``scalar_*`` vertex properties as scalar fields; MeshLab and open3d read the colours.
    """
    write_ply(path, points, colors, **{scalar_name: np.asarray(distances, dtype=np.float32)})
