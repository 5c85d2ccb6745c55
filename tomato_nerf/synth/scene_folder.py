"""The files of a synthetic scene folder besides its images, masks and depth maps: ``scene.json`` (read back as
:class:`SceneInfo`), ``transforms.json`` and the ``preview.png`` contact sheet (written by
:func:`~tomato_nerf.synth.scene.make_scene`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np
from PIL import Image

from tomato_nerf.errors import InputError
from tomato_nerf.synth.cameras import PinholeCamera
from tomato_nerf.synth.lighting import sun_direction
from tomato_nerf.synth.plant import PART_NAMES, Plant
from tomato_nerf.synth.video import VIDEO_FILE
from tomato_nerf.synth.visibility import neighbour_visibility

GENERATOR = "tomato-nerf synth"
TEST_EVERY = 8  # every 8th view (0, 8, 16, ...) is a test view, as in the paper's 7/8 : 1/8 split
FRAME_FILE = "frame_{:05d}.png"


@dataclass
class SceneInfo:
    """Where a synthetic scene lies and what is in it (also stored in ``scene.json``)."""

    path: Path
    kind: str
    seed: int
    views: int
    res: int
    fov_deg: float
    elevation_deg: float
    plant_height: float  # m, ground (pot base, z = 0) to the highest point
    bbox_min: list[float]  # plant and pot, m
    bbox_max: list[float]
    orbit_center: list[float]
    orbit_radius: float  # m, horizontal
    camera_height: float  # m above the ground
    fruit_count: int
    train_indices: list[int] = field(default_factory=list)
    test_indices: list[int] = field(default_factory=list)
    seconds: float = 0.0
    specular: bool = False  # Blinn-Phong highlights on fruit (view-dependent)
    exposure_drift: bool = False  # per-frame exposure / white-balance gains (scene.json 'exposure_gains')
    background: str = "infinity"  # 'infinity': direction-only environment; 'near': floor, walls, neighbours
    background_texture: str = "random"  # near only: 'random' (solid noise) or 'regular' (periodic, copies of the target)
    wobble: float = 0.0  # m, amplitude of the smooth hand-held height / radius variation (cameras.wobble_offsets)
    video: bool = False  # video.mp4 written (frame k = view k)

    @property
    def images_dir(self) -> Path:
        return self.path / "images"

    @property
    def masks_dir(self) -> Path:
        return self.path / "masks"

    @property
    def depth_dir(self) -> Path:
        return self.path / "depth"

    @property
    def transforms(self) -> Path:
        return self.path / "transforms.json"

    @property
    def gt_points(self) -> Path:
        return self.path / "gt_points.ply"

    @property
    def scene_json(self) -> Path:
        return self.path / "scene.json"

    @property
    def preview(self) -> Path:
        return self.path / "preview.png"

    @property
    def video_path(self) -> Path:
        return self.path / VIDEO_FILE

    @classmethod
    def load(cls, path: Path) -> "SceneInfo":
        """Read a scene written by :func:`make_scene`."""
        path = Path(path)
        meta = read_scene_json(path)
        if meta is None:
            raise InputError("not a synthetic scene folder (no scene.json written by 'tomato-nerf synth')", path=path)
        names = cls.__dataclass_fields__
        return cls(path=path, **{k: v for k, v in meta.items() if k in names and k != "path"})


def read_scene_json(path: Path) -> Optional[dict]:
    """The ``scene.json`` of a folder written by ``tomato-nerf synth``; None for any other folder."""
    try:
        meta = json.loads((path / "scene.json").read_text())
    except (OSError, ValueError):
        return None
    return meta if isinstance(meta, dict) and meta.get("generator") == GENERATOR else None


def write_transforms(path: Path, cameras: list[PinholeCamera], train: list[int], test: list[int], k1: float = 0.0) -> None:
    """nerfstudio's ``transforms.json``: one shared camera (pinhole, or OpenCV's radial ``k1``), the frames' files and
    poses, the splits."""
    cam = cameras[0]
    frames = [
        {
            "file_path": f"images/{FRAME_FILE.format(k)}",
            "mask_path": f"masks/{FRAME_FILE.format(k)}",
            "depth_file_path": f"depth/{FRAME_FILE.format(k)}",
            "transform_matrix": c.c2w.tolist(),
        }
        for k, c in enumerate(cameras)
    ]
    test_files = [frames[k]["file_path"] for k in test]
    meta = {
        "camera_model": "OPENCV",
        "fl_x": cam.fx,
        "fl_y": cam.fy,
        "cx": cam.cx,
        "cy": cam.cy,
        "w": cam.width,
        "h": cam.height,
        "k1": k1,
        "k2": 0.0,
        "p1": 0.0,
        "p2": 0.0,
        "frames": frames,
        "train_filenames": [frames[k]["file_path"] for k in train],
        # nerfstudio asks for the "val" split during training and "test" in ns-eval: same views for both.
        "val_filenames": test_files,
        "test_filenames": test_files,
        # synthetic scenes are metric (process-data writes the same field from a marker or a known length;
        # absent = relative units)
        "metric_scale": {"metres_per_unit": 1.0, "uncertainty": 0.0, "source": "synthetic"},
        # the floor the pot stands on (process-data writes the plane it finds): n . p + d = 0, n up
        "ground_plane": {"normal": [0.0, 0.0, 1.0], "offset": 0.0, "source": "synthetic"},
    }
    path.write_text(json.dumps(meta, indent=2))


def write_scene_json(
    path: Path,
    info: SceneInfo,
    plant: Plant,
    cloud,
    supersample: int,
    height_jitter: float,
    surroundings=None,
    gains=None,
    cameras=(),
    marker: Optional[dict] = None,
) -> None:
    """``scene.json``: :class:`SceneInfo` and what only the generator knows (fruit, pot, sun, surroundings)."""
    lo, hi = plant.aabb(include_pot=False)
    meta = {"generator": GENERATOR, "format_version": 1}
    meta.update({k: v for k, v in asdict(info).items() if k != "path"})
    radii = np.array([f.radii[0] for f in plant.fruit_info]) if plant.fruit_info else np.zeros(0)
    meta.update(
        {
            "units": "metres",
            "up": [0.0, 0.0, 1.0],
            "supersample": supersample,
            "height_jitter": height_jitter,
            "stem_top": plant.stem_top,
            "age_days": plant.age_days,
            "canopy_bbox_min": lo.tolist(),
            "canopy_bbox_max": hi.tolist(),
            "look_at": info.orbit_center,
            "test_every": TEST_EVERY,
            "depth": {"file_format": "uint16 png", "unit_scale_factor": 1e-3, "kind": "z-depth along the camera axis"},
            "gt_points": {"file": "gt_points.ply", "count": int(len(cloud.points)), "colors": "albedo (unlit)", "parts": {str(k): v for k, v in PART_NAMES.items()}},
            "fruit_radius_mean": float(radii.mean()) if len(radii) else 0.0,
            "fruit": [asdict(f) for f in plant.fruit_info],
            "pot": {
                "height": float(plant.pot.height[0]),
                "radius_bottom": float(plant.pot.r_bottom[0]),
                "radius_top": float(plant.pot.r_top[0]),
                "soil_z": float(plant.soil.centers[0, 2]),
            },
            "sun_direction": sun_direction().tolist(),
        }
    )
    if surroundings is not None:
        meta["surroundings"] = surroundings.describe()
        meta["surroundings"]["visibility"] = neighbour_visibility(plant, surroundings, list(cameras))
    if info.video:
        meta["video_file"] = {"file": VIDEO_FILE, "frames": info.views, "frame_to_view": "frame k (0-based) = view k = images/frame_{k:05d}.png"}
    if gains is not None:
        meta["exposure_gains"] = gains.tolist()  # per frame, linear RGB multipliers
    if marker is not None:
        meta["marker"] = marker  # the printed marker's true corners (metres, scene frame), see synth/marker.py
    path.write_text(json.dumps(meta, indent=2))


def write_preview(path: Path, tiles: list[np.ndarray], columns: int = 4) -> None:
    """Contact sheet: up to 8 views in rows of ``columns``, each tile at least 128 px (nearest upscaling)."""
    h = tiles[0].shape[0]
    scale = max(1, int(np.ceil(128 / h)))
    tiles = [t.repeat(scale, 0).repeat(scale, 1) for t in tiles]
    while len(tiles) % columns:
        tiles.append(np.full_like(tiles[0], 255))
    rows = [np.concatenate(tiles[i : i + columns], axis=1) for i in range(0, len(tiles), columns)]
    Image.fromarray(np.concatenate(rows, axis=0)).save(path)
