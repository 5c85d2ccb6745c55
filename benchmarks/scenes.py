"""The benchmark scenes, built on demand into a cache folder (synthetic ones carry their true surface)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, Optional

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
CACHE = REPO / ".cache" / "benchmark_scenes"


@dataclass
class Scene:
    name: str
    path: Path
    truth: Optional[Path]  # true surface (metres, the poses' frame), when known
    crop: Optional[tuple] = None  # (min xyz, max xyz) the clouds are cropped to before comparison


def _synth(kind: str, views: int, res: int) -> Callable[[Path], Scene]:
    def build(folder: Path) -> Scene:
        from tomato_nerf.synth import SceneInfo, make_scene

        info = SceneInfo.load(folder) if (folder / "scene.json").exists() else make_scene(folder, kind, views, res, seed=0)
        margin = 0.1 * info.plant_height
        crop = (tuple(v - margin for v in info.bbox_min), tuple(v + margin for v in info.bbox_max))
        return Scene(folder.name, folder, folder / "gt_points.ply", crop)

    return build


def _lego(res: int) -> Callable[[Path], Scene]:
    def build(folder: Path) -> Scene:
        from tomato_nerf.data.blender_scene import blender_to_nerfstudio

        if not (folder / "transforms.json").exists():
            blender_to_nerfstudio(SHARED_DATA / "lego400", folder, res, max_frames={"val": 4, "test": 25})
        return Scene(folder.name, folder, None)

    return build


SCENES: Dict[str, Callable[[Path], Scene]] = {
    "synth-tomato-128": _synth("tomato", 100, 128),
    "synth-cherry-128": _synth("cherry", 100, 128),
    "synth-tomato-64": _synth("tomato", 48, 64),
    "lego-100": _lego(100),
    "lego-200": _lego(200),
}


def get_scene(name: str) -> Scene:
    if name not in SCENES:
        raise SystemExit(f"unknown scene {name!r}; known: {', '.join(SCENES)}")
    return SCENES[name](CACHE / name)
