"""The benchmark scenes of ``configs/benchmarks/scenes.yaml``, built on demand into a cache folder (synthetic ones
carry their true surface). The YAML file's comments say where each comes from and which views are held out.
"""

from __future__ import annotations

import functools
import json
import shutil
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Dict, Literal, Optional

from benchmarks.yaml_config import CONFIGS, load
from tomato_nerf.errors import InputError
from tomato_nerf.staging import staged_dir

if TYPE_CHECKING:
    from benchmarks.capture_greenhouse import CaptureKind

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
CACHE = REPO / ".cache" / "benchmark_scenes"
SCENES_YAML = CONFIGS / "benchmarks" / "scenes.yaml"


@dataclass
class SceneSpec:
    """How one scene is made: ``synth`` (plant, views, resolution, background, specular, exposure_drift),
    ``lego`` (resolution), ``lego-subset`` (resolution, train_images), ``fern`` (downscale: LLFF's images_N),
    ``capture`` (capture, seed: a capture benchmark kind or capture condition run through ``process-data``: its
    poses, masks and metric scale), ``cycles`` (capture: a scene of configs/benchmarks/cycles_scenes.yaml, the
    Cycles world, run through ``process-data`` the same way)."""

    kind: Literal["synth", "lego", "lego-subset", "fern", "capture", "cycles"]
    plant: str = "tomato"
    views: int = 100
    resolution: int = 128
    train_images: int = 0
    downscale: int = 8
    background: Literal["infinity", "near"] = "infinity"
    """synth: a backdrop at infinity, or a floor, walls and neighbour plants with parallax (``synth --background``)."""
    specular: bool = False
    """synth: view-dependent highlights on fruit."""
    exposure_drift: bool = False
    """synth: per-frame exposure and white-balance gains."""
    seed: int = 0
    """synth, capture: the plant's seed (``synth --seed``)."""
    capture: str = "near-random-images"
    """capture: a kind of benchmarks.capture_greenhouse (``KINDS``) or a condition of benchmarks.capture_conditions
    (``CONDITIONS``, e.g. marker-down20), rendered, then ``process-data`` (:func:`capture_kind`)."""
    split: Literal["tuning", "release"] = "tuning"
    """Release scenes are run once at the end of a round, on a clean tree; only their rows are headline numbers."""

    @property
    def world(self) -> str:
        """Whose world the scene is: ours (``synth``), NeRF's Blender renders (``nerf-synthetic``) or a camera's."""
        return {"synth": "synth", "capture": "synth", "lego": "nerf-synthetic", "lego-subset": "nerf-synthetic",
                "fern": "real", "cycles": "cycles"}[self.kind]


@dataclass
class ScenesConfig:
    """configs/benchmarks/scenes.yaml."""

    scenes: Dict[str, SceneSpec]
    llff_hold: int = 8  # LLFF / NeRF convention: every 8th image is held out for testing
    lego_test_views: int = 8  # of lego's official 200 test views, evenly spaced (short CPU evaluation)
    lego_val_views: int = 4


@dataclass
class Scene:
    name: str
    path: Path
    truth: Optional[Path]  # true surface (metres, the poses' frame), when known
    crop: Optional[tuple] = None  # (min xyz, max xyz) the clouds are cropped to before comparison
    plant_height: Optional[float] = None  # metres, for the "C2C mean <= 1% of plant height" target
    traits_truth: Optional[Path] = None  # synth's traits_truth.json (every fruit, the plant's height; metres, truth frame)
    cloud_to_truth: Optional[list] = None  # 4x4: exported cloud -> the truth's frame (process-data scenes)
    capture_score: Optional[dict] = None  # process-data's poses, masks, marker scale error against the truth (capture scenes)
    split: str = "tuning"  # the scene's split (SceneSpec.split): release rows are the headline numbers
    world: str = "synth"  # whose world it is (SceneSpec.world)


def _synth(spec: SceneSpec) -> Callable[[Path], Scene]:
    def build(folder: Path) -> Scene:
        from tomato_nerf.synth import SceneInfo, make_scene

        if (folder / "scene.json").exists():
            info = SceneInfo.load(folder)
        else:
            info = make_scene(
                folder, spec.plant, spec.views, spec.resolution, seed=spec.seed, background=spec.background,
                specular=spec.specular, exposure_drift=spec.exposure_drift,
            )
        margin = 0.1 * info.plant_height
        crop = (tuple(v - margin for v in info.bbox_min), tuple(v + margin for v in info.bbox_max))
        truth = folder / "traits_truth.json"
        return Scene(folder.name, folder, folder / "gt_points.ply", crop, float(info.plant_height),
                     truth if truth.exists() else None)

    return build


def _lego(res: int, config: ScenesConfig) -> Callable[[Path], Scene]:
    def build(folder: Path) -> Scene:
        from tomato_nerf.data.blender_scene import blender_to_nerfstudio

        if not (folder / "transforms.json").exists():
            views = {"val": config.lego_val_views, "test": config.lego_test_views}
            blender_to_nerfstudio(SHARED_DATA / "lego400", folder, res, max_frames=views)
        return Scene(folder.name, folder, None)

    return build


def _lego_subset(res: int, train_images: int) -> Callable[[Path], Scene]:
    """lego at ``res`` px trained on the first ``train_images`` official train images (same test split)."""

    def build(folder: Path) -> Scene:
        if not (folder / "transforms.json").exists():
            base = get_scene(f"lego-{res}").path
            meta = json.loads((base / "transforms.json").read_text())
            meta["train_filenames"] = meta["train_filenames"][:train_images]
            keep = set(meta["train_filenames"]) | set(meta["val_filenames"]) | set(meta["test_filenames"])
            meta["frames"] = [frame for frame in meta["frames"] if frame["file_path"] in keep]
            with staged_dir(folder) as staging:
                (staging / "images").symlink_to(base / "images", target_is_directory=True)
                (staging / "transforms.json").write_text(json.dumps(meta, indent=1))
        return Scene(folder.name, folder, None)

    return build


def _fern(downscale: int, hold: int) -> Callable[[Path], Scene]:
    """The LLFF fern at images_<downscale>, every ``hold``-th image held out (LLFF's test protocol)."""

    def build(folder: Path) -> Scene:
        if not (folder / "transforms.json").exists():
            from tomato_nerf.capture.llff import import_llff

            with staged_dir(folder) as staging:
                meta = import_llff(SHARED_DATA / "fern", staging, downscale=downscale)
                names = [frame["file_path"] for frame in meta["frames"]]
                test = [name for i, name in enumerate(names) if i % hold == 0]
                meta["train_filenames"] = [name for i, name in enumerate(names) if i % hold != 0]
                meta["val_filenames"] = test
                meta["test_filenames"] = test
                (staging / "transforms.json").write_text(json.dumps(meta, indent=1))
        return Scene(folder.name, folder, None)

    return build


def capture_kind(name: str) -> "CaptureKind":
    """The capture called ``name``: a kind of the capture benchmark (benchmarks.capture_greenhouse.KINDS), else a
    condition of the capture-condition sweep (benchmarks.capture_conditions.CONDITIONS)."""
    from benchmarks.capture_conditions import CONDITIONS
    from benchmarks.capture_greenhouse import KINDS

    if name in KINDS:
        return KINDS[name]
    if name in CONDITIONS:
        return CONDITIONS[name]
    raise InputError(f"unknown capture {name!r}", SCENES_YAML,
                     f"use a capture kind ({', '.join(KINDS)}) or a capture condition ({', '.join(CONDITIONS)})")


def _process_capture(name: str, seed: int) -> dict:
    """process-data on capture ``name`` at ``seed`` as its own benchmark runs it (the same scene cache and run folder,
    ``capture_greenhouse.RUN_DIR/NAME-sSEED``), its row appended to that benchmark's results file: the capture
    benchmark's for a kind, the capture-condition sweep's for a condition (whose seed must be in one of its splits)."""
    from benchmarks import capture_conditions as conditions
    from benchmarks import capture_greenhouse as capture

    if name in capture.KINDS:
        bench = capture.Benchmark()
        row = capture.run_one(name, seed, bench)
    else:
        sweep = conditions.Sweep(split=conditions.split_of(seed))
        bench = capture.Benchmark(output=sweep.output, timeout=sweep.timeout)
        row = conditions.condition_row(name, seed, bench, sweep.split)
    with open(bench.output, "a") as out:
        out.write(json.dumps(row) + "\n")
    return row


def _copy_processed(folder: Path, processed: Path, process: Callable[[], dict], what: str) -> None:
    """``folder`` as a copy of the process-data run ``processed`` (made first by ``process``, a benchmark's row
    function, when its benchmark has not run it yet; InputError naming ``what`` when it is not ok)."""
    if (folder / "process_data.json").exists():
        return
    if not (processed / "process_data.json").exists():
        row = process()
        if row["status"] != "ok":
            raise InputError(f"process-data on {what}: {row['status']} ({row['error']})")
    with staged_dir(folder) as staging:
        shutil.copytree(processed, staging, dirs_exist_ok=True)


def _capture(spec: SceneSpec) -> Callable[[Path], Scene]:
    """A greenhouse-like synth capture (a kind of benchmarks.capture_greenhouse or a condition of
    benchmarks.capture_conditions) after ``process-data``: training sees its poses and masks, not the generator's; the
    true surface stays in the synth frame and the exported cloud is mapped there by the camera-centre similarity (the
    gauge no reconstruction knows), so C2C is in metres. When process-data gave the scene a metric scale (a marker),
    the synth traits truth comes with it: traits are measured in the processed frame at that scale (the fruit are
    matched through the similarity only), and ``capture_score["scale_error"]`` is the marker scale's error."""

    def build(folder: Path) -> Scene:
        from benchmarks import capture_greenhouse as capture
        from benchmarks.capture_conditions import scale_error
        from tomato_nerf.metrics.capture_scoring import export_to_truth, score_processed_scene
        from tomato_nerf.synth import SceneInfo
        from tomato_nerf.traits.frame import read_scene_frame

        kind = capture_kind(spec.capture)
        synth_scene, _ = capture.cached_scene(spec.capture, kind, spec.seed)
        _copy_processed(folder, capture.RUN_DIR / f"{spec.capture}-s{spec.seed}",
                        lambda: _process_capture(spec.capture, spec.seed), f"capture {spec.capture} seed {spec.seed}")
        info = SceneInfo.load(synth_scene)
        margin = 0.1 * info.plant_height
        crop = (tuple(v - margin for v in info.bbox_min), tuple(v + margin for v in info.bbox_max))
        score = score_processed_scene(folder, synth_scene, expected=kind.expected_frames).row()
        truth = synth_scene / "traits_truth.json"
        metric = read_scene_frame(folder / "transforms.json").units.metric  # the truth is in metres
        return Scene(folder.name, folder, synth_scene / "gt_points.ply", crop, float(info.plant_height),
                     traits_truth=truth if metric and truth.exists() else None,
                     cloud_to_truth=export_to_truth(folder, synth_scene).tolist(),
                     capture_score=score | {"capture": spec.capture, "seed": spec.seed,
                                            "scale_error": scale_error(folder, synth_scene)})

    return build


def _cycles(spec: SceneSpec) -> Callable[[Path], Scene]:
    """A Cycles-world scene (``spec.capture`` names it) after ``process-data``, as :func:`_capture` does for ours: the
    run of ``benchmarks.cycles_capture`` (made first when missing), the truth in the scene's metric frame."""

    def build(folder: Path) -> Scene:
        from benchmarks import capture_greenhouse as capture
        from benchmarks.capture_conditions import scale_error
        from benchmarks.cycles_capture import cycles_row
        from benchmarks.cycles_world.catalogue import cached_scene, load_catalogue
        from tomato_nerf.metrics.capture_scoring import export_to_truth, score_processed_scene
        from tomato_nerf.traits.frame import read_scene_frame

        catalogue = load_catalogue()
        rendered = cached_scene(spec.capture, catalogue)
        _copy_processed(folder, capture.RUN_DIR / spec.capture, lambda: cycles_row(spec.capture, catalogue),
                        f"Cycles scene {spec.capture}")
        truth = json.loads((rendered / "traits_truth.json").read_text())
        height = float(truth["plant_height"])
        crop = ((-0.6, -0.6, -0.1 * height), (0.6, 0.6, 1.1 * height))
        score = score_processed_scene(folder, rendered, expected=catalogue.spec(spec.capture).views).row()
        metric = read_scene_frame(folder / "transforms.json").units.metric
        return Scene(folder.name, folder, rendered / "gt_points.ply", crop, height,
                     traits_truth=rendered / "traits_truth.json" if metric else None,
                     cloud_to_truth=export_to_truth(folder, rendered).tolist(),
                     capture_score=score | {"capture": spec.capture, "scale_error": scale_error(folder, rendered)})

    return build


@functools.lru_cache(maxsize=None)
def load_scenes(path: Path = SCENES_YAML) -> ScenesConfig:
    """The scenes YAML (read once per process and path)."""
    return load(ScenesConfig, path)


def builder(spec: SceneSpec, config: ScenesConfig) -> Callable[[Path], Scene]:
    """The function that builds (or finds) a scene of ``spec`` in a folder."""
    if spec.kind == "synth":
        return _synth(spec)
    if spec.kind == "lego":
        return _lego(spec.resolution, config)
    if spec.kind == "lego-subset":
        return _lego_subset(spec.resolution, spec.train_images)
    if spec.kind == "capture":
        return _capture(spec)
    if spec.kind == "cycles":
        return _cycles(spec)
    return _fern(spec.downscale, config.llff_hold)


def get_scene(name: str) -> Scene:
    """The scene called ``name``, built into the cache on first use."""
    config = load_scenes()
    if name not in config.scenes:
        raise InputError(f"unknown scene {name!r}; known: {', '.join(config.scenes)}", SCENES_YAML, "add it to the file or pick a known one")
    spec = config.scenes[name]
    return replace(builder(spec, config)(CACHE / name), split=spec.split, world=spec.world)


if __name__ == "__main__":  # python -m benchmarks.scenes [NAME ...]: build scenes ahead of the runs
    import sys

    for scene_name in sys.argv[1:] or list(load_scenes().scenes):
        print(scene_name, get_scene(scene_name).path)
