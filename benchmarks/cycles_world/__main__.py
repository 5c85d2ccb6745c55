"""``python -m benchmarks.cycles_world --scenes NAME ...``: render the named Cycles scenes into the cache (those
already there are kept) and a contact sheet of them (``--sheet PNG``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional

import numpy as np
import tyro
from PIL import Image

from benchmarks.cycles_world.catalogue import CACHE, cached_scene, load_catalogue
from tomato_nerf.progress import CONSOLE


@dataclass
class RenderCommand:
    scenes: List[str] = field(default_factory=list)
    """Scene names of configs/benchmarks/cycles_scenes.yaml (none: the tuning scenes)."""
    cache: Path = CACHE
    sheet: Optional[Path] = None
    """Write a contact sheet (four views of each scene, one row per scene) here."""


def contact_sheet(folders: List[Path], path: Path, views: int = 4) -> None:
    rows = []
    for folder in folders:
        images = sorted((folder / "images").iterdir())
        picks = [images[int(k)] for k in np.linspace(0, len(images) - 1, views, endpoint=False)]
        rows.append(np.concatenate([np.asarray(Image.open(p).convert("RGB")) for p in picks], axis=1))
    width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0)), constant_values=255) for r in rows]
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.concatenate(rows, axis=0)).save(path)


def main(command: RenderCommand) -> None:
    catalogue = load_catalogue()
    names = command.scenes or [name for name, entry in catalogue.scenes.items() if entry.split == "tuning"]
    folders = []
    for name in names:
        folder = cached_scene(name, catalogue, command.cache)
        CONSOLE.log(f"{name}: {folder}")
        folders.append(folder)
    if command.sheet is not None:
        contact_sheet(folders, command.sheet)
        CONSOLE.log(f"contact sheet: {command.sheet}")


if __name__ == "__main__":
    main(tyro.cli(RenderCommand))
