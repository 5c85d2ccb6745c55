"""Tiny nerfstudio-data scenes with known geometry: a coloured sphere seen from an orbit.

Rendered with nerfstudio's own ray generation (``Cameras.generate_rays``) from the poses written to
``transforms.json``, 2x2 supersampled, so the scene's pixels, masks and poses agree in nerfstudio's
convention by construction, and the ground-truth surface is known exactly.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Literal, Optional, Sequence, Tuple

import numpy as np
import torch
from PIL import Image

from nerfstudio.cameras.cameras import Cameras, CameraType

SPHERE_CENTRE = np.array([0.3, -0.2, 0.4])
SPHERE_RADIUS = 0.6


def look_at_c2w(position: Sequence[float], target: Sequence[float] = (0, 0, 0), up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """OpenGL camera-to-world (4x4): the camera looks along its -z axis at ``target``."""
    position, target, up = (np.asarray(v, dtype=np.float64) for v in (position, target, up))
    z_axis = position - target
    z_axis /= np.linalg.norm(z_axis)
    x_axis = np.cross(up, z_axis)
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(z_axis, x_axis)
    c2w = np.eye(4)
    c2w[:3, 0], c2w[:3, 1], c2w[:3, 2], c2w[:3, 3] = x_axis, y_axis, z_axis, position
    return c2w


def render_sphere(
    c2w: np.ndarray, focal: float, resolution: int, centre=SPHERE_CENTRE, radius=SPHERE_RADIUS, supersample: int = 2
) -> Tuple[np.ndarray, np.ndarray]:
    """(colour [H, W, 3], coverage [H, W]) in [0, 1]: colour = 0.5 + 0.5 normal on the sphere, a sky gradient off it."""
    size = resolution * supersample
    camera = Cameras(
        camera_to_worlds=torch.tensor(c2w[:3, :4], dtype=torch.float32)[None],
        fx=focal * supersample,
        fy=focal * supersample,
        cx=size / 2.0,
        cy=size / 2.0,
        width=size,
        height=size,
        camera_type=CameraType.PERSPECTIVE,
    )
    rays = camera.generate_rays(camera_indices=0)
    origins = rays.origins.reshape(-1, 3).double().numpy()
    directions = rays.directions.reshape(-1, 3).double().numpy()
    offset = origins - np.asarray(centre)
    b = np.sum(offset * directions, axis=1)
    disc = b**2 - (np.sum(offset**2, axis=1) - radius**2)
    hit = disc > 0
    t = -b - np.sqrt(np.clip(disc, 0, None))
    hit &= t > 0
    normals = (offset + t[:, None] * directions) / radius
    sky = np.stack([0.35 + 0.25 * directions[:, 2], 0.45 + 0.1 * directions[:, 0], 0.6 - 0.2 * directions[:, 1]], 1)
    colour = np.where(hit[:, None], 0.5 + 0.5 * normals, sky)
    colour = colour.reshape(resolution, supersample, resolution, supersample, 3).mean(axis=(1, 3))
    coverage = hit.astype(np.float64).reshape(resolution, supersample, resolution, supersample).mean(axis=(1, 3))
    return colour, coverage


def sphere_surface_points(count: int = 4000, seed: int = 0, centre=SPHERE_CENTRE, radius=SPHERE_RADIUS) -> np.ndarray:
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(count, 3))
    return np.asarray(centre) + radius * v / np.linalg.norm(v, axis=1, keepdims=True)


def write_ascii_ply(path: Path, points: np.ndarray) -> None:
    header = [
        "ply",
        "format ascii 1.0",
        f"element vertex {len(points)}",
        "property float x",
        "property float y",
        "property float z",
        "property uchar red",
        "property uchar green",
        "property uchar blue",
        "end_header",
    ]
    rows = [f"{x:.6f} {y:.6f} {z:.6f} 128 128 128" for x, y, z in points]
    path.write_text("\n".join(header + rows) + "\n")


def make_sphere_scene(
    out_dir: Path,
    resolution: int = 32,
    views: Tuple[int, int, int] = (12, 2, 2),
    mode: Literal["rgba", "masks", "rgb"] = "rgba",
    with_ply: bool = False,
    fov_deg: float = 45.0,
    orbit_radius: float = 4.0,
) -> Path:
    """Write a sphere scene (train/val/test = ``views``) as nerfstudio data; returns ``out_dir``.

    mode: "rgba" = RGBA PNGs with alpha = coverage; "masks" = opaque RGB PNGs + ``mask_path`` PNGs
    (coverage >= 0.5); "rgb" = opaque RGB PNGs, no masks. ``with_ply`` adds SfM-like points
    (the sphere's surface + 1% far outliers) as ``ply_file_path``.
    """
    out_dir = Path(out_dir)
    (out_dir / "images").mkdir(parents=True, exist_ok=True)
    if mode == "masks":
        (out_dir / "masks").mkdir(exist_ok=True)
    focal = 0.5 * resolution / math.tan(math.radians(fov_deg) / 2)
    total = sum(views)
    frames, names = [], []
    for index in range(total):
        azimuth = 2 * math.pi * index / total
        elevation = math.radians(15.0 if index % 2 == 0 else 40.0)
        position = orbit_radius * np.array(
            [math.cos(azimuth) * math.cos(elevation), math.sin(azimuth) * math.cos(elevation), math.sin(elevation)]
        )
        c2w = look_at_c2w(position)
        colour, coverage = render_sphere(c2w, focal, resolution)
        name = f"images/frame_{index:03d}.png"
        frame = {"file_path": name, "transform_matrix": c2w.tolist()}
        if mode == "rgba":
            rgba = np.concatenate([np.where(coverage[..., None] > 0, colour, 0.0), coverage[..., None]], axis=-1)
            Image.fromarray((rgba * 255 + 0.5).astype(np.uint8), "RGBA").save(out_dir / name)
        else:
            Image.fromarray((colour * 255 + 0.5).astype(np.uint8), "RGB").save(out_dir / name)
        if mode == "masks":
            mask_name = f"masks/frame_{index:03d}.png"
            Image.fromarray(((coverage >= 0.5) * 255).astype(np.uint8), "L").save(out_dir / mask_name)
            frame["mask_path"] = mask_name
        frames.append(frame)
        names.append(name)
    transforms = {
        "camera_model": "OPENCV",
        "fl_x": focal,
        "fl_y": focal,
        "cx": resolution / 2.0,
        "cy": resolution / 2.0,
        "w": resolution,
        "h": resolution,
        "frames": frames,
        "train_filenames": names[: views[0]],
        "val_filenames": names[views[0] : views[0] + views[1]],
        "test_filenames": names[views[0] + views[1] :],
    }
    if with_ply:
        points = sphere_surface_points(2000)
        rng = np.random.default_rng(1)
        outliers = rng.uniform(-3.0, 3.0, size=(20, 3))
        write_ascii_ply(out_dir / "sparse_pc.ply", np.concatenate([points, outliers]))
        transforms["ply_file_path"] = "sparse_pc.ply"
    (out_dir / "transforms.json").write_text(json.dumps(transforms, indent=1))
    return out_dir


def to_normalised_frame(points: np.ndarray, dataparser_outputs) -> torch.Tensor:
    """Original-frame points -> the dataparser's normalised frame (scale * (R p + t))."""
    transform = dataparser_outputs.dataparser_transform.double()
    p = torch.from_numpy(np.asarray(points, dtype=np.float64))
    return (dataparser_outputs.dataparser_scale * (p @ transform[:3, :3].T + transform[:3, 3])).float()


def lego_dir() -> Optional[Path]:
    """The shared lego400 scene, or None when ../shared/data is absent."""
    path = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "lego400"
    return path if (path / "transforms_train.json").exists() else None
