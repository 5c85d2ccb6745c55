"""Import an LLFF scene (``poses_bounds.npy`` + ``images_N``) as a nerfstudio ``transforms.json``.

LLFF convention (Mildenhall et al. 2019, ``imgs2poses.py``): each row of ``poses_bounds.npy``
holds 17 numbers: a 3x5 matrix [R | t | hwf] row-major, then the near and far depth bounds. The
rotation columns are the camera axes (down, right, back) in world coordinates, t is the camera
centre and hwf = (height, width, focal) of the full-resolution images. nerfstudio wants OpenGL
camera axes (right, up, back): R_gl = [c1, -c0, c2]. The world frame is COLMAP's, so
``sparse/0/points3D.bin`` (when present) is written as ``sparse_pc.ply`` without change.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np
from jaxtyping import Float
from PIL import Image

from tomato_nerf.capture.frames import IMAGE_EXTENSIONS
from tomato_nerf.errors import InputError
from tomato_nerf.point_cloud_io import read_colmap_points3d, write_ply


@dataclass
class LlffPoses:
    """Camera-to-world poses (OpenGL axes), full-size intrinsics and depth bounds of an LLFF scene."""

    c2w: Float[np.ndarray, "n 4 4"]
    height: float
    width: float
    focal: float
    bounds: Float[np.ndarray, "n 2"]


def read_poses_bounds(path: Path) -> LlffPoses:
    """Parse ``poses_bounds.npy`` into OpenGL camera-to-world matrices (see the module docstring)."""
    if not path.exists():
        raise InputError("poses_bounds.npy not found", path=path, fix="pass an LLFF scene folder")
    try:
        array = np.load(path)
    except (ValueError, OSError) as error:
        raise InputError(f"cannot be read ({error})", path=path) from None
    if array.ndim != 2 or array.shape[1] != 17 or len(array) == 0:
        raise InputError(f"has shape {array.shape}, expected (N, 17)", path=path, fix="pass LLFF poses_bounds.npy")
    matrices = array[:, :15].reshape(-1, 3, 5)
    down, right, back, centre = (matrices[:, :, i] for i in range(4))
    c2w = np.tile(np.eye(4), (len(array), 1, 1))
    c2w[:, :3, 0], c2w[:, :3, 1], c2w[:, :3, 2], c2w[:, :3, 3] = right, -down, back, centre
    height, width, focal = matrices[0, :, 4]
    return LlffPoses(c2w=c2w, height=float(height), width=float(width), focal=float(focal), bounds=array[:, 15:17])


def available_levels(scene: Path) -> Dict[int, Path]:
    """{downscale factor: folder} for ``images`` (1) and ``images_N`` folders holding images."""
    levels: Dict[int, Path] = {}
    for folder in scene.iterdir():
        if not folder.is_dir():
            continue
        if folder.name == "images":
            factor = 1
        elif folder.name.startswith("images_") and folder.name[7:].isdigit():
            factor = int(folder.name[7:])
        else:
            continue
        if any(p.suffix.lower() in IMAGE_EXTENSIONS for p in folder.iterdir()):
            levels[factor] = folder
    return levels


def choose_level(scene: Path, downscale: Optional[int], max_size: Optional[int], full_long_side: float) -> Tuple[int, Path]:
    """The requested ``images_N`` folder, or the largest whose long side is <= ``max_size``."""
    levels = available_levels(scene)
    if not levels:
        raise InputError("holds no images/ or images_N/ folder", path=scene, fix="pass an LLFF scene folder")
    if downscale is not None:
        if downscale not in levels:
            have = ", ".join(levels[f].name for f in sorted(levels))
            raise InputError(f"has no images_{downscale}/ (it has {have})", path=scene, fix="pick one of those with --downscale")
        return downscale, levels[downscale]
    fitting = [f for f in levels if not max_size or full_long_side / f <= max_size]
    factor = min(fitting) if fitting else max(levels)
    return factor, levels[factor]


def _sparse_points(scene: Path) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    """(xyz, rgb) of ``sparse/0/points3D.bin``; None when the scene has none (or it holds no point)."""
    points_path = scene / "sparse" / "0" / "points3D.bin"
    if not points_path.exists():
        return None
    try:
        xyz, rgb = read_colmap_points3d(points_path)
    except ValueError as error:
        raise InputError("is not a COLMAP points3D.bin file (truncated or another format)", path=points_path) from error
    return (xyz, rgb) if len(xyz) else None


def import_llff(
    scene: Path, output: Path, downscale: Optional[int] = None, max_size: Optional[int] = 1600
) -> Dict[str, Any]:
    """Write ``output/images`` (a copy of the chosen ``images_N``), ``transforms.json`` and ``sparse_pc.ply``.

    Intrinsics are scaled from the full-size hwf to the chosen images: fx = f * W_img / W_full,
    fy = f * H_img / H_full, principal point at the image centre (LLFF's pinhole model).
    Returns the transforms dictionary that was written.
    """
    if not scene.is_dir():
        raise InputError("is not a folder", path=scene, fix="pass an LLFF scene folder (with poses_bounds.npy)")
    poses = read_poses_bounds(scene / "poses_bounds.npy")
    factor, folder = choose_level(scene, downscale, max_size, max(poses.width, poses.height))
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXTENSIONS)
    if len(files) != len(poses.c2w):
        raise InputError(
            f"{len(files)} images but poses_bounds.npy has {len(poses.c2w)} poses", path=folder,
            fix="the folder must hold exactly one image per pose",
        )
    sizes = {Image.open(p).size for p in files}
    if len(sizes) != 1:
        raise InputError(f"images of different sizes {sorted(sizes)}", path=folder)
    width, height = sizes.pop()
    if abs(width / height - poses.width / poses.height) > 0.02:
        raise InputError(
            f"images are {width}x{height} but the poses are for {poses.width:.0f}x{poses.height:.0f}", path=folder
        )
    (output / "images").mkdir(parents=True, exist_ok=True)
    frames: List[Dict[str, Any]] = []
    for path, c2w, bounds in zip(files, poses.c2w, poses.bounds):
        shutil.copyfile(path, output / "images" / path.name)
        frames.append(
            {
                "file_path": f"images/{path.name}",
                "transform_matrix": c2w.tolist(),
                "llff_bounds": [float(bounds[0]), float(bounds[1])],
            }
        )
    transforms: Dict[str, Any] = {
        "camera_model": "OPENCV",
        "w": width,
        "h": height,
        "fl_x": poses.focal * width / poses.width,
        "fl_y": poses.focal * height / poses.height,
        "cx": width / 2.0,
        "cy": height / 2.0,
        "k1": 0.0,
        "k2": 0.0,
        "p1": 0.0,
        "p2": 0.0,
        "frames": frames,
        "applied_transform": np.eye(4)[:3].tolist(),
        "llff_source_level": folder.name,
    }
    points = _sparse_points(scene)
    if points is not None:
        write_ply(output / "sparse_pc.ply", *points)
        transforms["ply_file_path"] = "sparse_pc.ply"
    return transforms
