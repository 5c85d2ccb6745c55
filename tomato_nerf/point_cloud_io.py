"""Point-cloud files, read and written by open3d (and COLMAP's ``points3D.bin`` by nerfstudio's reader).

- :func:`write_ply` / :func:`read_ply`: binary PLY with float xyz, uchar rgb and any other per-point
  property, each with its own type (open3d's tensor point cloud keeps the dtype of every attribute).
  nerfstudio's dataparser reads such a file as ``ply_file_path`` (it loads xyz and rgb with open3d);
  CloudCompare imports extra float properties (``scalar_*``) as scalar fields.
- :func:`read_xyz`: the coordinates of any cloud open3d reads (PLY, PCD, XYZ, PTS; a mesh PLY's vertices),
  in float64 (open3d's legacy reader parses text formats in double precision, the tensor one in float).
- :func:`read_colmap_points3d`: xyz and rgb of a COLMAP sparse model's ``points3D.bin``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, Optional, Tuple, Union

import numpy as np
from jaxtyping import Float, UInt8

PathLike = Union[str, Path]


@dataclass
class PointCloud:
    """The arrays of a PLY vertex element."""

    points: Float[np.ndarray, "n 3"]
    """xyz (float64)."""
    colors: Optional[UInt8[np.ndarray, "n 3"]] = None
    """red, green, blue (uchar), None when the file has no colours."""
    attributes: Dict[str, np.ndarray] = field(default_factory=dict)
    """Other properties by name, in their file dtype: ``normals`` (n, 3) from nx, ny, nz; the rest (n,)."""


def _as_uint8_colors(colors: np.ndarray) -> UInt8[np.ndarray, "n 3"]:
    """uint8 colours as they are; float colours in [0, 1] rounded to the nearest of 256 levels."""
    colors = np.asarray(colors)
    if colors.dtype == np.uint8:
        return colors.reshape(-1, 3)
    return np.clip(np.round(colors.astype(np.float64) * 255.0), 0, 255).astype(np.uint8).reshape(-1, 3)


def write_ply(
    path: PathLike,
    points: Float[np.ndarray, "n 3"],
    colors: Optional[np.ndarray] = None,
    **attributes: np.ndarray,
) -> None:
    """Binary little-endian PLY: float xyz, uchar rgb (uint8, or float in [0, 1]; omitted when None) and
    one property per keyword (``normals`` (n, 3) -> float nx, ny, nz; any (n,) array keeps its dtype).

    Raises ValueError for an empty cloud (open3d writes none) and OSError when the file cannot be written.
    """
    import open3d as o3d

    points = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    if len(points) == 0:
        raise ValueError(f"{path}: a PLY point cloud needs at least one point")
    cloud = o3d.t.geometry.PointCloud()
    cloud.point.positions = o3d.core.Tensor(points)
    if colors is not None:
        cloud.point.colors = o3d.core.Tensor(np.ascontiguousarray(_as_uint8_colors(colors)))
    for name, values in attributes.items():
        values = np.asarray(values)
        if name == "normals":
            values = values.astype(np.float32).reshape(-1, 3)
        elif values.ndim == 1:
            values = values[:, None]  # open3d stores a scalar attribute as (n, 1)
        if len(values) != len(points):
            raise ValueError(f"{path}: attribute {name!r} has {len(values)} rows for {len(points)} points")
        cloud.point[name] = o3d.core.Tensor(np.ascontiguousarray(values))
    if not o3d.t.io.write_point_cloud(str(path), cloud):
        raise OSError(f"{path}: open3d could not write the PLY file")


def read_ply(path: PathLike) -> PointCloud:
    """Every vertex property of a PLY file (ASCII or binary, e.g. nerfstudio's ``sparse_pc.ply``).

    Raises ValueError when open3d finds no vertices with x, y, z (not a PLY point cloud, or unreadable).
    """
    import open3d as o3d

    cloud = o3d.t.io.read_point_cloud(str(path))
    if "positions" not in cloud.point:
        raise ValueError(f"{path}: not a readable PLY point cloud")
    # copies, not views: a view keeps open3d's allocator's memory alive past the cloud, and open3d reports that
    # memory as leaked at exit and exits with status 1 (seen after loading a nerfstudio pipeline in the process)
    arrays = {name: np.array(cloud.point[name].numpy(), copy=True) for name in cloud.point}
    del cloud
    points = arrays.pop("positions").astype(np.float64)
    colors = arrays.pop("colors", None)
    if colors is not None and colors.dtype != np.uint8:
        colors = _as_uint8_colors(colors)
    attributes = {name: values if name == "normals" else values.reshape(-1) for name, values in arrays.items()}
    return PointCloud(points=points, colors=colors, attributes=attributes)


def read_xyz(path: PathLike) -> Float[np.ndarray, "n 3"]:
    """xyz (float64) of any point cloud open3d reads; a mesh PLY gives its vertices. NaN / inf points are
    kept (for the caller to report); an unreadable or empty file gives an empty (0, 3) array."""
    import open3d as o3d

    cloud = o3d.io.read_point_cloud(str(path), remove_nan_points=False, remove_infinite_points=False)
    points = np.asarray(cloud.points)
    if len(points) == 0 and Path(path).suffix.lower() == ".ply":
        points = np.asarray(o3d.io.read_triangle_mesh(str(path)).vertices)
    return np.asarray(points, dtype=np.float64).reshape(-1, 3)


def read_colmap_points3d(path: PathLike) -> Tuple[Float[np.ndarray, "n 3"], UInt8[np.ndarray, "n 3"]]:
    """(xyz, rgb) of a COLMAP ``points3D.bin`` (nerfstudio's reader: one file, not the whole model as
    pycolmap needs). Raises ValueError when the file is truncated or its records do not fill it."""
    import struct

    from nerfstudio.data.utils.colmap_parsing_utils import read_points3D_binary

    path = Path(path)
    try:
        records = read_points3D_binary(path)
    except (struct.error, ValueError, MemoryError, OverflowError) as error:
        raise ValueError(f"{path}: not a COLMAP points3D.bin file (truncated or another format)") from error
    xyz = np.array([p.xyz for p in records.values()], dtype=np.float64).reshape(-1, 3)
    rgb = np.array([p.rgb for p in records.values()], dtype=np.uint8).reshape(-1, 3)
    # Each record (COLMAP docs, "Output format"): uint64 id, 3 float64 xyz, 3 uint8 rgb, float64 error,
    # uint64 track length L, L x (int32 image id, int32 point2D index): 51 + 8 L bytes.
    expected = 8 + sum(51 + 8 * len(p.image_ids) for p in records.values())
    if expected != path.stat().st_size:
        raise ValueError(f"{path}: not a COLMAP points3D.bin file (size does not match its point records)")
    return xyz, rgb
