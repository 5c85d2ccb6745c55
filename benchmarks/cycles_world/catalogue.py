"""``configs/benchmarks/cycles_scenes.yaml``: the Cycles world's named scenes, and their render cache."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Dict, Literal

from benchmarks.cycles_world.scene import CyclesScene, render_scene
from benchmarks.yaml_config import CONFIGS, load
from tomato_nerf.errors import InputError

REPO = Path(__file__).resolve().parents[2]
CACHE = REPO / ".cache" / "cycles_scenes"
CYCLES_YAML = CONFIGS / "benchmarks" / "cycles_scenes.yaml"


@dataclass
class SceneDefaults:
    views: int = 40
    res: int = 256
    elevation_deg: float = 20.0
    radius: float = 1.1
    marker_size: float = 0.15


@dataclass
class CatalogueEntry:
    kind: Literal["tomato", "cherry"]
    seed: int
    split: Literal["tuning", "release"]
    video: bool = False
    """Filmed as a video (motion blur, H.264) rather than photos."""


@dataclass
class Catalogue:
    scenes: Dict[str, CatalogueEntry]
    defaults: SceneDefaults = field(default_factory=SceneDefaults)

    def spec(self, name: str) -> CyclesScene:
        if name not in self.scenes:
            raise InputError(f"{CYCLES_YAML}: no Cycles scene {name!r}", fix=f"use one of {', '.join(self.scenes)}")
        entry, d = self.scenes[name], self.defaults
        return replace(CyclesScene(), kind=entry.kind, seed=entry.seed, views=d.views, res=d.res,
                       elevation_deg=d.elevation_deg, radius=d.radius, marker_size=d.marker_size,
                       video=entry.video)


def load_catalogue(path: Path = CYCLES_YAML) -> Catalogue:
    return load(Catalogue, path)


def cached_scene(name: str, catalogue: Catalogue, cache: Path = CACHE) -> Path:
    """The scene folder of ``name``, rendered first when the cache does not hold it whole."""
    folder = cache / name
    if not (folder / "scene.json").exists():
        cache.mkdir(parents=True, exist_ok=True)
        render_scene(catalogue.spec(name), folder)
    return folder
