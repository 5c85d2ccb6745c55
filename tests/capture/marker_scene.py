"""A tiny posed capture with ArUco markers of known size lying on a textured ground plane (metres).

Each pixel (row i, column j) is the mean of 3 x 3 rays through (j + (a + 0.5) / 3, i + (b + 0.5) / 3) in
COLMAP's pixel convention, undistorted with the camera's k1 (cv2.undistortPoints) and intersected with the
plane z = 0, so the images carry the same conventions as a process-data scene (OPENCV intrinsics, OpenGL
camera-to-world in transforms.json). :func:`as_if_from_sfm` moves the true poses into a random similarity
frame (scale, rotation, offset), as SfM would give them.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, Sequence, Tuple

import cv2
import numpy as np
from PIL import Image
from scipy import ndimage
from scipy.spatial.transform import Rotation

OPENGL_TO_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass(frozen=True)
class Marker:
    marker_id: int
    centre: Tuple[float, float]
    """(x, y) on the ground, metres."""
    size: float
    """Side of the outer black square, metres."""
    angle_deg: float = 0.0


@dataclass
class MarkerScene:
    image_dir: Path
    transforms: Dict[str, Any]
    """nerfstudio transforms.json dict with the true (metric) poses."""
    markers: Tuple[Marker, ...]


def look_at_c2w(centre: np.ndarray, target: np.ndarray) -> np.ndarray:
    """OpenGL camera-to-world looking from ``centre`` at ``target`` with world +z up."""
    back = centre - target
    back /= np.linalg.norm(back)
    right = np.cross([0.0, 0.0, 1.0], back)
    right /= np.linalg.norm(right)
    up = np.cross(back, right)
    c2w = np.eye(4)
    c2w[:3, :3] = np.stack([right, up, back], axis=1)
    c2w[:3, 3] = centre
    return c2w


def _ground_texture(seed: int, cells: int = 512, extent: float = 1.6) -> Tuple[np.ndarray, float]:
    """(cells x cells x 3 texture over [-extent/2, extent/2]^2, metres per cell): blobs at several scales."""
    rng = np.random.default_rng(seed)
    texture = np.zeros((cells, cells))
    for sigma, weight in ((24, 0.5), (8, 0.35), (2.5, 0.3)):
        layer = ndimage.gaussian_filter(rng.normal(size=(cells, cells)), sigma)
        texture += weight * layer / layer.std()
    texture = 0.45 + 0.12 * texture
    tint = np.stack([texture * 1.05, texture * 0.95, texture * 0.8], axis=-1)
    return np.clip(tint, 0.05, 0.85), extent / cells


def _shade(points: np.ndarray, texture: np.ndarray, cell: float, markers: Sequence[Marker], dictionary) -> np.ndarray:
    """RGB of ground points (n, 2): texture, then each marker on a white square one cell wider each side."""
    cells = texture.shape[0]
    coords = (points / cell + cells / 2 - 0.5).T[::-1]  # (row, column) of each point in the texture
    rgb = np.stack([ndimage.map_coordinates(texture[..., c], coords, order=1, mode="nearest") for c in range(3)], -1)
    for marker in markers:
        bits = dictionary.markerSize + 2
        pattern = cv2.aruco.generateImageMarker(dictionary, marker.marker_id, bits * 20).astype(np.float64) / 255.0
        angle = np.deg2rad(marker.angle_deg)
        rotation = np.array([[np.cos(angle), np.sin(angle)], [-np.sin(angle), np.cos(angle)]])
        local = (points - np.asarray(marker.centre)) @ rotation.T / marker.size  # marker's black square: [-0.5, 0.5]^2
        quiet = np.all(np.abs(local) <= 0.5 + 1.0 / bits, axis=1)
        inside = np.all(np.abs(local) <= 0.5, axis=1)
        rgb[quiet] = 0.95
        # image rows run along -y on the ground (the marker is seen upright from above with x right)
        uv = np.stack([(0.5 - local[inside, 1]) * pattern.shape[0] - 0.5, (local[inside, 0] + 0.5) * pattern.shape[1] - 0.5])
        value = ndimage.map_coordinates(pattern, uv, order=1, mode="nearest")
        rgb[inside] = (0.05 + 0.9 * value)[:, None]
    return rgb


def render_marker_scene(
    folder: Path,
    markers: Sequence[Marker] = (Marker(0, (0.0, 0.0), 0.10, 20.0), Marker(1, (0.17, -0.10), 0.10, -35.0)),
    views: int = 8,
    size: Tuple[int, int] = (320, 240),
    focal: float = 300.0,
    k1: float = -0.04,
    seed: int = 0,
    dictionary_name: str = "DICT_4X4_50",
    supersample: int = 3,
) -> MarkerScene:
    """``views`` cameras on a ring (radius 0.45 m, height 0.5 m, azimuth jitter) looking at the markers."""
    rng = np.random.default_rng(seed)
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary_name))
    texture, cell = _ground_texture(seed)
    width, height = size
    intrinsics = np.array([[focal, 0.0, width / 2], [0.0, focal, height / 2], [0.0, 0.0, 1.0]])
    distortion = np.array([k1, 0.0, 0.0, 0.0])
    offsets = (np.arange(supersample) + 0.5) / supersample
    jj, ii, aa, bb = np.meshgrid(np.arange(width), np.arange(height), offsets, offsets, indexing="xy")
    pixels = np.stack([jj + aa, ii + bb], axis=-1).reshape(-1, 1, 2)
    rays = cv2.undistortPoints(pixels, intrinsics, distortion).reshape(-1, 2)
    rays = np.concatenate([rays, np.ones((len(rays), 1))], axis=1)
    target = np.mean([m.centre for m in markers], axis=0)
    folder.mkdir(parents=True, exist_ok=True)
    frames = []
    for view in range(views):
        azimuth = 2 * np.pi * view / views + rng.uniform(-0.2, 0.2)
        centre = np.array([target[0] + 0.45 * np.cos(azimuth), target[1] + 0.45 * np.sin(azimuth), 0.5 + rng.uniform(-0.05, 0.05)])
        c2w = look_at_c2w(centre, np.array([target[0], target[1], 0.0]) + rng.normal(0, 0.02, 3))
        directions = rays @ (c2w @ OPENGL_TO_OPENCV)[:3, :3].T
        hit = centre[:2] + directions[:, :2] * (-centre[2] / directions[:, 2:3])
        rgb = _shade(hit, texture, cell, markers, dictionary)
        # a camera: the sub-pixel rays' light is averaged in linear light, then encoded to sRGB (as a phone does)
        linear = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
        mean = linear.reshape(height, width, supersample * supersample, 3).mean(axis=2)
        image = np.where(mean <= 0.0031308, 12.92 * mean, 1.055 * np.power(mean, 1 / 2.4) - 0.055)
        name = f"frame_{view + 1:05d}.png"
        Image.fromarray(np.round(image * 255).astype(np.uint8)).save(folder / name)
        frames.append({"file_path": f"images/{name}", "transform_matrix": c2w.tolist()})
    transforms = {
        "w": width, "h": height, "fl_x": focal, "fl_y": focal, "cx": width / 2, "cy": height / 2,
        "k1": k1, "k2": 0.0, "p1": 0.0, "p2": 0.0, "camera_model": "OPENCV", "frames": frames,
    }
    return MarkerScene(folder, transforms, tuple(markers))


def as_if_from_sfm(transforms: Dict[str, Any], scale: float, seed: int = 1) -> Dict[str, Any]:
    """The same cameras in a world x' = scale Q x + t (random rotation Q, offset t): metres_per_unit = 1 / scale."""
    rng = np.random.default_rng(seed)
    rotation = Rotation.random(random_state=seed).as_matrix()
    offset = rng.normal(0, 3.0, 3)
    moved = copy.deepcopy(transforms)
    for frame in moved["frames"]:
        c2w = np.array(frame["transform_matrix"])
        c2w[:3, :3] = rotation @ c2w[:3, :3]
        c2w[:3, 3] = scale * rotation @ c2w[:3, 3] + offset
        frame["transform_matrix"] = c2w.tolist()
    return moved
