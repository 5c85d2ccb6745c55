"""Read and write coloured point clouds as binary PLY (the ``sparse_pc.ply`` nerfstudio loads with open3d)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Tuple

import numpy as np
from jaxtyping import Float, UInt8

_VERTEX_DTYPE = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")])


def write_ply(path: Path, points: Float[np.ndarray, "n 3"], colors: Optional[UInt8[np.ndarray, "n 3"]] = None) -> None:
    """Binary little-endian PLY with float xyz and uchar rgb (grey when ``colors`` is None)."""
    points = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    if colors is None:
        colors = np.full(points.shape, 128, dtype=np.uint8)
    vertices = np.empty(len(points), dtype=_VERTEX_DTYPE)
    for axis, name in enumerate("xyz"):
        vertices[name] = points[:, axis]
    for axis, name in enumerate(("red", "green", "blue")):
        vertices[name] = np.asarray(colors, dtype=np.uint8).reshape(-1, 3)[:, axis]
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(points)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    with open(path, "wb") as file:
        file.write(header.encode("ascii"))
        file.write(vertices.tobytes())


def read_ply(path: Path) -> Tuple[Float[np.ndarray, "n 3"], UInt8[np.ndarray, "n 3"]]:
    """Points and colours of a PLY written by :func:`write_ply` (binary)."""
    with open(path, "rb") as file:
        count = 0
        while True:
            line = file.readline().decode("ascii").strip()
            if line.startswith("element vertex"):
                count = int(line.split()[-1])
            if line == "end_header":
                break
        vertices = np.frombuffer(file.read(count * _VERTEX_DTYPE.itemsize), dtype=_VERTEX_DTYPE)
    points = np.stack([vertices[name] for name in "xyz"], axis=1).astype(np.float32)
    colors = np.stack([vertices[name] for name in ("red", "green", "blue")], axis=1)
    return points, colors
