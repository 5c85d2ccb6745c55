"""The benchmark scenes, built on demand into a cache folder (synthetic ones carry their true surface).

==================  ==============================================  =====================================
scene               source                                          test views
==================  ==============================================  =====================================
synth-tomato-128    ``tomato-nerf synth`` tomato, 100 views, 128 px  every 8th view (13), true surface known
synth-cherry-128    ``tomato-nerf synth`` cherry, 100 views, 128 px  every 8th view (13), true surface known
synth-tomato-64     ``tomato-nerf synth`` tomato, 48 views, 64 px    every 8th view (6), true surface known
lego-100, lego-200  ../shared/data/lego400 resized to 100 / 200 px   official test split (8 of its 200,
                                                                    evenly spaced, to keep CPU eval short)
lego-100-train25/50 lego-100 with the first 25 / 50 official train   as lego-100
                    images (citrus study: number of train images)
fern                ../shared/data/fern images_8 (504x378, LLFF)     every 8th image (0, 8, 16) as LLFF's
                                                                    ``llffhold = 8``; no true surface
==================  ==============================================  =====================================
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, Optional

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
CACHE = REPO / ".cache" / "benchmark_scenes"
LLFF_HOLD = 8  # LLFF / NeRF convention: every 8th image is held out for testing
LEGO_TEST_VIEWS = 8  # of the official 200 test views, evenly spaced: nerfacto renders ~1k rays/s on this CPU


@dataclass
class Scene:
    name: str
    path: Path
    truth: Optional[Path]  # true surface (metres, the poses' frame), when known
    crop: Optional[tuple] = None  # (min xyz, max xyz) the clouds are cropped to before comparison
    plant_height: Optional[float] = None  # metres, for the "C2C mean <= 1% of plant height" target


def _synth(kind: str, views: int, res: int) -> Callable[[Path], Scene]:
    def build(folder: Path) -> Scene:
        from tomato_nerf.synth import SceneInfo, make_scene

        info = SceneInfo.load(folder) if (folder / "scene.json").exists() else make_scene(folder, kind, views, res, seed=0)
        margin = 0.1 * info.plant_height
        crop = (tuple(v - margin for v in info.bbox_min), tuple(v + margin for v in info.bbox_max))
        return Scene(folder.name, folder, folder / "gt_points.ply", crop, float(info.plant_height))

    return build


def _lego(res: int) -> Callable[[Path], Scene]:
    def build(folder: Path) -> Scene:
        from tomato_nerf.data.blender_scene import blender_to_nerfstudio

        if not (folder / "transforms.json").exists():
            blender_to_nerfstudio(SHARED_DATA / "lego400", folder, res, max_frames={"val": 4, "test": LEGO_TEST_VIEWS})
        return Scene(folder.name, folder, None)

    return build


def _replace_folder(staging: Path, folder: Path) -> None:
    if folder.exists():
        shutil.rmtree(folder)
    os.replace(staging, folder)


def _lego_subset(res: int, train_images: int) -> Callable[[Path], Scene]:
    """lego at ``res`` px trained on the first ``train_images`` official train images (same test split)."""

    def build(folder: Path) -> Scene:
        if not (folder / "transforms.json").exists():
            base = get_scene(f"lego-{res}").path
            meta = json.loads((base / "transforms.json").read_text())
            meta["train_filenames"] = meta["train_filenames"][:train_images]
            keep = set(meta["train_filenames"]) | set(meta["val_filenames"]) | set(meta["test_filenames"])
            meta["frames"] = [frame for frame in meta["frames"] if frame["file_path"] in keep]
            folder.parent.mkdir(parents=True, exist_ok=True)
            staging = Path(tempfile.mkdtemp(prefix=f".{folder.name}-", dir=folder.parent))
            (staging / "images").symlink_to(base / "images", target_is_directory=True)
            (staging / "transforms.json").write_text(json.dumps(meta, indent=1))
            _replace_folder(staging, folder)
        return Scene(folder.name, folder, None)

    return build


def _fern(downscale: int) -> Callable[[Path], Scene]:
    """The LLFF fern at images_<downscale>, every LLFF_HOLD-th image held out (LLFF's test protocol)."""

    def build(folder: Path) -> Scene:
        if not (folder / "transforms.json").exists():
            from tomato_nerf.capture.llff import import_llff

            folder.parent.mkdir(parents=True, exist_ok=True)
            staging = Path(tempfile.mkdtemp(prefix=f".{folder.name}-", dir=folder.parent))
            try:
                meta = import_llff(SHARED_DATA / "fern", staging, downscale=downscale)
                names = [frame["file_path"] for frame in meta["frames"]]
                test = [name for i, name in enumerate(names) if i % LLFF_HOLD == 0]
                meta["train_filenames"] = [name for i, name in enumerate(names) if i % LLFF_HOLD != 0]
                meta["val_filenames"] = test
                meta["test_filenames"] = test
                (staging / "transforms.json").write_text(json.dumps(meta, indent=1))
                _replace_folder(staging, folder)
            finally:
                if staging.exists():
                    shutil.rmtree(staging, ignore_errors=True)
        return Scene(folder.name, folder, None)

    return build


SCENES: Dict[str, Callable[[Path], Scene]] = {
    "synth-tomato-128": _synth("tomato", 100, 128),
    "synth-cherry-128": _synth("cherry", 100, 128),
    "synth-tomato-64": _synth("tomato", 48, 64),
    "lego-100": _lego(100),
    "lego-200": _lego(200),
    "lego-100-train25": _lego_subset(100, 25),
    "lego-100-train50": _lego_subset(100, 50),
    "fern": _fern(8),
}


def get_scene(name: str) -> Scene:
    """The scene called ``name``, built into the cache on first use."""
    if name not in SCENES:
        raise SystemExit(f"unknown scene {name!r}; known: {', '.join(SCENES)}")
    return SCENES[name](CACHE / name)


if __name__ == "__main__":  # python -m benchmarks.scenes [NAME ...]: build scenes ahead of the runs
    import sys

    for scene_name in sys.argv[1:] or list(SCENES):
        print(scene_name, get_scene(scene_name).path)
