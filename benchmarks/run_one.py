"""One benchmark run in its own process: train a method for a wall-clock budget, evaluate, export, compare.

    python -m benchmarks.run_one --method tomato-nerf-fast --scene synth-tomato-128 --budget-s 600 --output X.jsonl \
        [--overrides silhouette_loss_mult 0.0 datamanager.multiscale False] [--tag ablation/silhouette-off] [--threads 1]

Appends one JSON line: method, preset flags (overrides), scene, budget, iterations done, rays/s, peak RSS,
PSNR/SSIM/LPIPS (per scale when multiscale), cloud accuracy against the true surface, the machine, and a
training curve (wall time, step, training-batch PSNR) sampled every few seconds. A run that diverges is
recorded with ``"diverged": true``, not dropped.

``--overrides NAME VALUE`` sets ``config.pipeline.model.NAME``; ``datamanager.NAME VALUE`` sets the data manager's
field instead (e.g. ``datamanager.multiscale False``). A value is parsed as a bool, int, float or string, in that
order, and must fit the field's type (an int is accepted for a float field); the row stores them as given.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Dict, List, Optional, Sequence, Tuple

import torch

from benchmarks.harness import machine_info
from benchmarks.run_one_markers import TRAINED_MARKER
from benchmarks.peers import configure_peer, is_peer
from benchmarks.capture_greenhouse import git_commit
from benchmarks.scenes import get_scene
from benchmarks.yaml_config import Scalar
from tomato_nerf.errors import InputError, exit_on_user_error

if TYPE_CHECKING:
    from tomato_nerf.workflow import TrainResult

CURVE_EVERY_S = 5.0  # seconds between two points of the training curve


def apply_overrides(config, overrides: Dict[str, Scalar]) -> None:
    """Set model (or ``datamanager.``-prefixed data manager) fields; an unknown name or a value of another type
    than the field's is an InputError, not a no-op."""
    for key, value in overrides.items():
        target, name = config.pipeline.model, key
        if key.startswith("datamanager."):
            target, name = config.pipeline.datamanager, key.split(".", 1)[1]
        elif key.startswith("model."):
            name = key.split(".", 1)[1]
        if not hasattr(target, name):
            raise InputError(f"--overrides {key}: {type(target).__name__} has no field {name!r}")
        current = getattr(target, name)
        if isinstance(current, bool) != isinstance(value, bool) and current is not None:
            raise InputError(f"--overrides {key} {value!r}: the field is {type(current).__name__}, not {type(value).__name__}")
        if isinstance(current, float) and isinstance(value, int):
            value = float(value)
        setattr(target, name, value)


def train_with_curve(config, curve: List[dict]) -> Tuple["TrainResult", float]:
    """:func:`tomato_nerf.workflow.train`, appending (seconds, step, train-batch PSNR, loss) to ``curve`` every
    CURVE_EVERY_S of training and at the step the time budget stops it; returns the result and its set-up seconds.
    The curve's clock is the time budget's (from the start of ``Trainer.train``)."""
    from tomato_nerf.workflow import train

    next_point = {"t": 0.0}

    def record(step: int, trainer) -> None:
        elapsed = time.perf_counter() - trainer.train_started_at
        if elapsed < next_point["t"] and not trainer.stop_training:
            return
        psnr = trainer.last_step.metrics_dict.get("psnr")
        curve.append(
            {
                "t": round(elapsed, 2),
                "step": int(step),
                "train_psnr": float(psnr.detach()) if isinstance(psnr, torch.Tensor) else psnr,
                "loss": float(trainer.last_step.loss.detach()),
            }
        )
        next_point["t"] = elapsed + CURVE_EVERY_S

    result = train(config, step_callback=record)
    return result, result.setup_seconds


@contextlib.contextmanager
def time_limit(seconds: float):
    """Raise TimeoutError in the main thread after ``seconds`` (ns-export spins while too few points pass its filter)."""

    def expire(signum, frame):
        raise TimeoutError(f"gave up after {seconds:g} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def cloud_accuracy(config_path: Path, scene, work: Path, num_points: int, method: str, reuse: bool = False) -> Dict[str, object]:
    """Export the cloud and compare it with the scene's true surface (same frame, cropped to the plant box)."""
    from tomato_nerf.geometry import CompareOptions, compare_files

    # only our Tomato-NeRF presets output normals; tiny-nerf and nerfacto get open3d's
    cloud = work / "export" / "point_cloud.ply"
    if not (reuse and cloud.exists()):  # reuse: an earlier export finished, only its comparison failed
        from tomato_nerf.workflow import export_point_cloud

        cloud = export_point_cloud(config_path, work / "export", num_points, model_normals=method.startswith("tomato-nerf"))
    import numpy as np
    import open3d as o3d

    if scene.cloud_to_truth is not None:  # a process-data scene: into the truth's frame (benchmarks.scenes._capture)
        cloud = _transformed_cloud(cloud, np.asarray(scene.cloud_to_truth), work / "export" / "point_cloud_truth_frame.ply")
    points = np.asarray(o3d.io.read_point_cloud(str(cloud)).points)
    low, high = np.asarray(scene.crop[0]), np.asarray(scene.crop[1])
    inside = int(np.all((points >= low) & (points <= high), axis=1).sum())
    if inside == 0:  # nothing to compare: say where the cloud is instead (e.g. an undertrained model's background)
        distance = np.linalg.norm(points - 0.5 * (low + high), axis=1) if len(points) else np.zeros(1)
        return {"points_exported": int(len(points)), "points_in_crop": 0, "median_distance_to_plant_centre_m": float(np.median(distance))}
    options = CompareOptions(align="none", units="m", sor_neighbors=20, crop_min=scene.crop[0], crop_max=scene.crop[1])
    result = compare_files(cloud, scene.truth, output_dir=work / "compare", options=options).to_dict()
    return {
        "pred_to_truth_mm": result["pred_to_ref"],
        "truth_to_pred_mm": result["ref_to_pred"],
        "fscore": result["fscore"],
        "points_exported": int(len(points)),
        "points_in_crop": inside,
    }


def _transformed_cloud(cloud: Path, matrix, output: Path) -> Path:
    """``cloud`` mapped by the 4x4 similarity ``matrix`` (points, and normals by its rotation), written to ``output``."""
    import numpy as np
    import open3d as o3d

    pcd = o3d.io.read_point_cloud(str(cloud))
    pcd.transform(np.asarray(matrix, dtype=np.float64))  # open3d: normals by the rotation part, renormalised
    o3d.io.write_point_cloud(str(output), pcd)
    return output


def traits_row(cloud: Path, scene, work: Path, run_dir: Optional[Path] = None) -> Dict[str, object]:
    """``tomato-nerf traits`` on the exported cloud (fruit sized on ``run_dir``'s field when given, as the command
    does for a run), scored against the scene's traits truth (fruit precision / recall / F1, median diameter errors,
    height error), with its seconds; an error is recorded. The cloud stays in the scene's frame and units (a
    process-data scene's: its marker's metres); only the fruit matching goes through ``scene.cloud_to_truth``."""
    from tomato_nerf.traits.scoring import traits_against_truth

    start = time.perf_counter()
    try:
        result = traits_against_truth(cloud, scene.path, work / "traits", scene.name, run_dir=run_dir,
                                      truth=scene.traits_truth, cloud_to_truth=scene.cloud_to_truth)
    except Exception as error:  # the run's other numbers stand
        result = {"error": f"{type(error).__name__}: {error}"}
    if "measured" in result:
        measured = result.pop("measured")
        result = result.pop("against_truth") | {"fruit_count": measured["fruit_count"], "height_m": measured["plant"]["height_m"]}
    result["seconds"] = time.perf_counter() - start
    return result


@dataclass
class RunOneCommand:
    """One benchmark run: train for a wall-clock budget, evaluate, export, compare; one JSON line appended."""

    method: str
    scene: str
    budget_s: float
    output: Path
    rays: Optional[int] = None
    """rays per batch (default: the preset's)"""
    threads: Optional[int] = None
    """torch threads while training"""
    eval_threads: Optional[int] = None
    """torch threads for eval/export (default: all cores)"""
    export_points: int = 40_000
    """points ns-export keeps (the plant only, for our models)"""
    export_timeout_s: float = 420.0
    """give up the export after this long"""
    work_dir: Optional[Path] = None
    tag: str = ""
    """free label stored with the row (e.g. ablation/silhouette-off)"""
    overrides: Dict[str, Scalar] = field(default_factory=dict)
    """fields set on the method's config, NAME VALUE pairs (model field, or datamanager.NAME)"""


def main(argv: Optional[Sequence[str]] = None) -> None:
    import tyro

    args = tyro.cli(RunOneCommand, args=argv, description=__doc__)
    with exit_on_user_error():
        run(args)


def run(args: RunOneCommand) -> None:
    if args.threads:
        torch.set_num_threads(args.threads)

    from tomato_nerf import workflow
    from tomato_nerf.trainer import TrainingDiverged

    scene = get_scene(args.scene)
    work = args.work_dir or Path(tempfile.mkdtemp(prefix=f"bench-{args.method}-"))
    config = workflow.method_trainer_config(args.method, scene.path, work / "runs", 10**9, args.budget_s, args.rays)
    if is_peer(args.method):
        configure_peer(config)
    overrides = dict(args.overrides)
    apply_overrides(config, overrides)
    row: Dict[str, object] = {
        "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "commit": git_commit(),
        "split": scene.split,
        "world": scene.world,
        "method": args.method,
        "overrides": overrides,
        "tag": args.tag,
        "scene": args.scene,
        "budget_s": args.budget_s,
        "rays_per_batch": config.pipeline.datamanager.train_num_rays_per_batch,
        "multiscale": bool(getattr(config.pipeline.datamanager, "multiscale", False)),
        "plant_height_m": scene.plant_height,
        "capture": scene.capture_score,
        "load_average_at_start": os.getloadavg()[0],
        "machine": machine_info(),
        "diverged": False,
    }
    curve: List[dict] = []
    trained = None
    try:
        trained, setup_seconds = train_with_curve(config, curve)
        row["setup_seconds"] = setup_seconds
        scene_model = getattr(config.pipeline.datamanager, "scene_model", None)  # decided by ns-train's save_config
        if scene_model is not None:
            row["scene_background"] = {"model": scene_model.background, "reason": scene_model.background_reason}
    except TrainingDiverged as error:
        row.update({"diverged": True, "error": str(error)})
    row["train_curve"] = curve
    work.mkdir(parents=True, exist_ok=True)
    (work / TRAINED_MARKER).touch()  # the suite runner may start the next timed runs beside this one's evaluation
    if trained is not None:
        row.update(
            {
                "iterations": trained.steps,
                "train_seconds": trained.train_seconds,
                "rays_per_s": trained.steps * row["rays_per_batch"] / trained.train_seconds,
                "peak_rss_train_mib": workflow.peak_rss_mib(),
            }
        )
        # evaluation and export are not timed against the budget: use every core (the partner run may be done),
        # at a low priority, so they slow down the timed training of a run beside them as little as possible
        torch.set_num_threads(args.eval_threads or os.cpu_count() or 1)
        os.nice(10)
        start = time.perf_counter()
        try:  # a failure after training is recorded; the trained model stays in work_dir to redo it
            row["image_metrics"] = workflow.evaluate(trained.config_path)
        except Exception as error:
            row["eval_error"] = f"{type(error).__name__}: {error}"
        row["eval_seconds"] = time.perf_counter() - start
        if scene.truth is not None:
            start = time.perf_counter()
            try:
                with time_limit(args.export_timeout_s):
                    row["cloud_metrics"] = cloud_accuracy(trained.config_path, scene, work, args.export_points, args.method)
            except Exception as error:  # keep the image metrics of a run whose export fails
                row["export_error"] = f"{type(error).__name__}: {error}"
            row["export_seconds"] = time.perf_counter() - start
        cloud = work / "export" / "point_cloud.ply"
        if scene.traits_truth is not None and cloud.exists():
            row["traits"] = traits_row(cloud, scene, work, trained.config_path.parent)
        row["work_dir"] = str(work)
    row["peak_rss_mib"] = workflow.peak_rss_mib()
    args.output.parent.mkdir(parents=True, exist_ok=True)
    with open(args.output, "a") as out:
        out.write(json.dumps(row) + "\n")
    print(json.dumps({k: v for k, v in row.items() if k != "train_curve"}, indent=1))


if __name__ == "__main__":
    main()
