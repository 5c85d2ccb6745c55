"""The plant frame: up = +z, the ground (pot base) at z = 0, and the unit of length (metres or relative).

- Up: the orbit's axis. With the cameras of the scene (``transforms.json``, OpenGL camera-to-world), it is
  the normal of the plane through the camera centres, turned to the side the cameras' up vectors point to;
  a cloud without cameras is taken as z-up. Clouds are in the frame ``ns-export --save-world-frame True``
  writes: transforms.json's frame before its ``applied_transform`` (process-data's axis swap), so the up axis
  is mapped back through it; synth scenes have none.
- Scale: ``transforms.json``'s ``metric_scale.metres_per_unit`` (written by ``synth``, and by ``process-data``
  from a marker or a known length). Without it, lengths stay in the cloud's own ("relative") units.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
from jaxtyping import Float

from tomato_nerf.errors import InputError


@dataclass(frozen=True)
class Units:
    metres_per_unit: Optional[float]
    """None: relative units (no metric scale known)."""
    uncertainty: float = 0.0
    source: str = "none"

    @property
    def metric(self) -> bool:
        return self.metres_per_unit is not None

    @property
    def length_unit(self) -> str:
        return "m" if self.metric else "relative units"

    @property
    def small_unit(self) -> str:
        """Unit of fruit diameters: mm when metric."""
        return "mm" if self.metric else "relative units"

    @property
    def small_factor(self) -> float:
        """Plant-frame lengths (metres when metric) to :attr:`small_unit`."""
        return 1000.0 if self.metric else 1.0


RELATIVE = Units(metres_per_unit=None)


@dataclass(frozen=True)
class SceneFrame:
    up: Float[np.ndarray, " 3"]
    up_source: str
    units: Units
    ground_offset: Optional[float] = None
    """d of the ground plane ``up . p + d = 0`` in cloud units (transforms.json's ``ground_plane``), or None: the
    cloud's lowest point is taken as the ground."""


def read_scene_frame(transforms: Optional[Path]) -> SceneFrame:
    """Up axis and units from a scene's ``transforms.json`` (None: z-up, relative units)."""
    if transforms is None:
        return SceneFrame(np.array([0.0, 0.0, 1.0]), "assumed +z (no scene cameras given)", RELATIVE)
    try:
        meta = json.loads(Path(transforms).read_text())
    except (OSError, ValueError) as error:
        raise InputError(f"cannot read the scene's transforms.json ({error})", path=transforms) from None
    units = RELATIVE
    scale = meta.get("metric_scale")
    if isinstance(scale, dict) and scale.get("metres_per_unit"):
        value = float(scale["metres_per_unit"])
        if not (np.isfinite(value) and value > 0):
            raise InputError(f"metric_scale.metres_per_unit must be positive, got {value}", path=transforms)
        units = Units(value, float(scale.get("uncertainty", 0.0)), str(scale.get("source", "unknown")))
    c2w = [np.asarray(f["transform_matrix"], dtype=np.float64) for f in meta.get("frames", []) if "transform_matrix" in f]
    if len(c2w) < 3:
        return SceneFrame(np.array([0.0, 0.0, 1.0]), "assumed +z (fewer than 3 cameras)", units)
    ground = meta.get("ground_plane")
    if isinstance(ground, dict) and "normal" in ground and "offset" in ground:
        normal = np.asarray(ground["normal"], dtype=np.float64)
        offset = float(ground["offset"])
        if normal.shape != (3,) or not (np.all(np.isfinite(normal)) and np.isfinite(offset)) or np.linalg.norm(normal) == 0:
            raise InputError(f"ground_plane must hold a 3-vector normal and a finite offset, got {ground}", path=transforms)
        length = float(np.linalg.norm(normal))
        return SceneFrame(normal / length, f"normal of the ground plane ({ground.get('source', 'transforms.json')})",
                          units, offset / length)
    up = orbit_up(np.stack(c2w))
    if "applied_transform" in meta:  # process-data: the cloud ns-export writes is in the frame before it
        up = original_frame_direction(up, meta["applied_transform"], transforms)
    return SceneFrame(up, "normal of the plane through the camera centres (orbit axis)", units)


def original_frame_direction(direction: Float[np.ndarray, " 3"], applied_transform, transforms: Path) -> Float[np.ndarray, " 3"]:
    """A direction of transforms.json's frame in the frame before its ``applied_transform`` A (nerfstudio's
    "original data" frame, which ``ns-export --save-world-frame True`` writes): d_original = A^-1 d_saved."""
    matrix = np.asarray(applied_transform, dtype=np.float64)
    if matrix.shape not in ((3, 4), (4, 4)) or not np.all(np.isfinite(matrix)):
        raise InputError(f"applied_transform must be a 3x4 or 4x4 matrix, got shape {matrix.shape}", path=transforms)
    try:
        mapped = np.linalg.solve(matrix[:3, :3], direction)
    except np.linalg.LinAlgError:
        raise InputError("applied_transform is singular", path=transforms) from None
    return mapped / np.linalg.norm(mapped)


def orbit_up(c2w: Float[np.ndarray, "n 4 4"]) -> Float[np.ndarray, " 3"]:
    """Unit normal of the best plane through the camera centres (SVD), signed by the mean camera up vector."""
    centres = c2w[:, :3, 3]
    mean_up = c2w[:, :3, 1].mean(axis=0)  # OpenGL: +y of the camera is up in its image
    _, singular, vt = np.linalg.svd(centres - centres.mean(axis=0))
    if singular[1] < 1e-6 * max(singular[0], 1e-12):  # centres on a line: no orbit plane
        normal = mean_up
    else:
        normal = vt[2]
    normal = normal / np.linalg.norm(normal)
    return normal if normal @ mean_up >= 0 else -normal


def rotation_to_z(up: Float[np.ndarray, " 3"]) -> Float[np.ndarray, "3 3"]:
    """A rotation taking the unit vector ``up`` to +z (Rodrigues; the identity when it already is)."""
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    z = np.array([0.0, 0.0, 1.0])
    v, c = np.cross(up, z), float(up @ z)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1.0 + c)


@dataclass(frozen=True)
class PlantFrame:
    """``p_plant = scale * R p_cloud + offset``: z up, ground z = 0, metres when metric."""

    rotation: Float[np.ndarray, "3 3"]
    offset: Float[np.ndarray, " 3"]
    scale: float

    def apply(self, points: Float[np.ndarray, "n 3"]) -> Float[np.ndarray, "n 3"]:
        return self.scale * points @ self.rotation.T + self.offset

    def to_cloud(self, points: Float[np.ndarray, "n 3"]) -> Float[np.ndarray, "n 3"]:
        return ((points - self.offset) / self.scale) @ self.rotation


def plant_frame(points: Float[np.ndarray, "n 3"], scene: SceneFrame) -> PlantFrame:
    """Rotate ``scene.up`` to +z and put the ground at z = 0: the scene's ground plane (z = s (up . p + d)), or
    without one the lowest point (the pot base). Points below a known ground (a radiance field's haze under the
    floor) keep z < 0 and never lift the plant's top."""
    rotation = rotation_to_z(scene.up)
    scale = scene.units.metres_per_unit or 1.0
    if scene.ground_offset is not None:
        return PlantFrame(rotation, np.array([0.0, 0.0, scale * scene.ground_offset]), scale)
    rotated = scale * points @ rotation.T
    return PlantFrame(rotation, np.array([0.0, 0.0, -rotated[:, 2].min()]), scale)
