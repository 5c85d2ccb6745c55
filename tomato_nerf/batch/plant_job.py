"""One plant through the whole chain into ``OUT/<name>/``: the one function both the Ray and sequential paths run.

process-data (for images / video rows) -> train -> evaluate -> export the point cloud -> compare with the
truth (when given). The work happens in ``OUT/.<name>.resume/`` (:mod:`tomato_nerf.batch.resume`): a killed or
interrupted plant continues there from its last checkpoint on the rerun; a complete one is moved into
``OUT/<name>/`` through :func:`staged_dir`, so that folder is either complete with its ``done.json`` record or
absent. A failure leaves ``OUT/<name>/failed.json`` only (retried from scratch on a rerun).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Dict, Optional

from tomato_nerf.batch import resume
from tomato_nerf.batch.manifest import PlantSpec
from tomato_nerf.errors import InputError, TrainingDiverged
from tomato_nerf.staging import staged_dir

DONE_NAME = "done.json"
FAILED_NAME = "failed.json"


@dataclass(frozen=True)
class PlantOptions:
    """The batch-wide defaults a manifest row may override (``method``, ``budget_s``)."""

    method: str = "tomato-nerf-fast"
    budget_s: float = 600.0
    max_iterations: Optional[int] = None
    rays_per_batch: Optional[int] = None
    num_points: int = 30_000
    steps_per_save: Optional[int] = None
    """Checkpoint every this many steps (None: the method's own): a killed worker loses at most these."""


def running_marker(output_dir: Path, name: str) -> Path:
    """``OUT/.<name>.running``: written (with the batch's run id) while a worker runs the plant, for the
    driver's "running" count on Ray, where a task's start is not reported."""
    return Path(output_dir) / f".{name}.running"


def one_line_reason(error: BaseException) -> str:
    """Our own errors carry their message; anything else is ``Type: first line`` (a bug, to be reported)."""
    if isinstance(error, SystemExit):
        return f"nerfstudio exited (code {error.code})"
    first = (str(error).strip().splitlines() or [""])[0]
    if isinstance(error, (InputError, TrainingDiverged)):
        return first
    return f"{type(error).__name__}: {first}" if first else type(error).__name__


def finished_record(plant_dir: Path) -> Optional[Dict[str, Any]]:
    """The ``done.json`` of a plant finished by an earlier run, or None."""
    try:
        return json.loads((plant_dir / DONE_NAME).read_text())
    except (OSError, ValueError):
        return None


def _prepare_scene(spec: PlantSpec, work: Path) -> Path:
    if spec.source_kind == "scene":
        return spec.source
    if (work / "scene" / "transforms.json").is_file():  # made by an interrupted attempt (written atomically)
        return work / "scene"
    from tomato_nerf.capture.command import ImagesCommand, VideoCommand

    command = ImagesCommand if spec.source_kind == "images" else VideoCommand
    command(data=spec.source, output_dir=work / "scene").run()
    return work / "scene"


def _train(spec: PlantSpec, options: PlantOptions, scene: Path, work: Path) -> Dict[str, Any]:
    """Train, or continue from the latest checkpoint of an interrupted attempt; ``trained.json`` marks it done."""
    from tomato_nerf import workflow
    from tomato_nerf.progress import CONSOLE

    try:
        return json.loads((work / resume.TRAINED_NAME).read_text())
    except (OSError, ValueError):
        pass
    method, budget = spec.method or options.method, spec.budget_s or options.budget_s
    config = workflow.method_trainer_config(method, scene, work / "runs", options.max_iterations, budget,
                                            options.rays_per_batch)
    if options.steps_per_save is not None:
        config.steps_per_save = options.steps_per_save
    original = {"max_num_iterations": config.max_num_iterations, "max_train_seconds": config.max_train_seconds}
    resumed = resume.resume_training(config, work, budget)
    if resumed is None:
        shutil.rmtree(work / "runs", ignore_errors=True)  # a run killed before its first checkpoint
    step, spent = resumed if resumed is not None else (None, 0.0)
    if resumed is not None and (config.max_num_iterations == 0 or config.max_train_seconds == 0):
        CONSOLE.log(f"{spec.name}: its checkpoint at step {step} ends the training (iterations or budget used up)")
        steps, config_path = step + 1, config.get_base_dir() / "config.yml"
    else:
        if resumed is not None:
            CONSOLE.log(f"{spec.name}: resuming from its checkpoint at step {step} ({spent:.0f} s trained before)")
        resume.start_training_clock(work, spent)
        trained = workflow.train(config)
        steps, config_path = trained.steps, trained.config_path
    if resumed is not None:
        resume.restore_run_config(config_path, original)
    record = {"steps": steps, "resumed_from_step": step, "config": str(config_path.relative_to(work))}
    (work / resume.TRAINED_NAME).write_text(json.dumps(record))
    return record


def _chain(spec: PlantSpec, options: PlantOptions, work: Path) -> Dict[str, Any]:
    from tomato_nerf import workflow

    scene = _prepare_scene(spec, work)
    trained = _train(spec, options, scene, work)
    config_path = work / trained["config"]
    metrics = workflow.evaluate(config_path, work / "eval.json")
    method = spec.method or options.method
    cloud = workflow.export_point_cloud(  # only our methods output normals (as benchmarks/run_one.py decides)
        config_path, work / "export", num_points=options.num_points, model_normals=method.startswith("tomato-nerf")
    )
    c2c_mean_mm = None
    if spec.truth is not None:
        accuracy = workflow.cloud_accuracy(cloud, spec.truth, work / "compare", sor_neighbors=20)
        c2c_mean_mm = float(accuracy["pred_to_ref"]["mean"])
    return {"steps": trained["steps"], "resumed_from_step": trained["resumed_from_step"], "psnr": metrics.get("psnr"),
            "c2c_mean_mm": c2c_mean_mm, "method": method} | _traits(cloud, scene, work / "traits", config_path.parent)


def _traits(cloud: Path, scene: Path, output_dir: Path, run_dir: Path) -> Dict[str, Any]:
    """``tomato-nerf traits`` on the plant's cloud (PLANT/traits/): its height, in metres when the scene has a
    metric scale ("rel" otherwise), and fruit count. A cloud without fruit-coloured points is the plant's result,
    recorded with its one line, not a failure of the plant."""
    from tomato_nerf.traits.command import write_scene_traits

    try:
        data = write_scene_traits(cloud, scene, output_dir, scene.name, run_dir=run_dir)
    except InputError as error:
        return {"traits_note": one_line_reason(error)}
    metric = data["units"]["metric"]
    height = next(value for key, value in data["plant"].items() if key.startswith("height_"))
    return {"height": height, "height_unit": "m" if metric else "rel", "fruit_count": data["fruit_count"]}


def _publish(work: Path, target: Path) -> None:
    """The complete work folder becomes ``target`` in one rename (inside :func:`staged_dir`, which replaces an
    older ``target``, e.g. a failed.json), its run configs first rewritten to name ``target`` (idempotent)."""
    from tomato_nerf.workflow import retarget_run_configs

    retarget_run_configs(work, target)  # ns-viewer / ns-export --load-config on the moved run
    with staged_dir(target) as final:
        os.replace(work, final)  # a folder onto the empty staging folder: one atomic rename
        for name in resume.BOOKKEEPING:
            (final / name).unlink(missing_ok=True)


def run_plant(spec: PlantSpec, options: PlantOptions, output_dir: Path, run_id: str = "") -> Dict[str, Any]:
    """Run one plant (skip it when ``OUT/<name>/done.json`` exists, continue it when it was interrupted) and
    return its summary record.

    Never raises for a plant's own failure: the record says ``failed`` with the one-line reason. Ctrl-C (and a
    kill) leaves the work folder for the rerun to resume.
    """
    target = Path(output_dir) / spec.name
    earlier = finished_record(target)
    if earlier is not None:
        return {**earlier, "skipped": True}
    for stale in Path(output_dir).glob(f".{spec.name}.partial-*"):  # a killed worker's staging folder
        shutil.rmtree(stale, ignore_errors=True)
    marker = running_marker(output_dir, spec.name)
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text(run_id)
    start = time.perf_counter()
    record: Dict[str, Any] = {"name": spec.name, "status": "done", "reason": "", "steps": None, "psnr": None,
                              "c2c_mean_mm": None, "resumed_from_step": None, "method": spec.method or options.method}
    work = resume.work_dir(output_dir, spec.name)
    try:
        resume.open_work_dir(work, {"spec": _spec_dict(spec), "options": asdict(options)})
        done = work / DONE_NAME
        if done.is_file():  # complete, killed while being moved into place
            record = json.loads(done.read_text())
        else:
            record.update(_chain(spec, options, work))
            record["seconds"] = round(time.perf_counter() - start, 1)
            done.write_text(json.dumps({**record, "spec": _spec_dict(spec)}, indent=1))
        _publish(work, target)
    except (Exception, SystemExit) as error:  # a plant's failure (nerfstudio's sys.exit too) is its record; Ctrl-C stops all
        shutil.rmtree(work, ignore_errors=True)  # a retry starts over (the error may be in what was made so far)
        record.update(status="failed", reason=one_line_reason(error), seconds=round(time.perf_counter() - start, 1))
        with staged_dir(target) as failed:
            (failed / FAILED_NAME).write_text(json.dumps({**record, "spec": _spec_dict(spec)}, indent=1))
    finally:
        marker.unlink(missing_ok=True)
    record.pop("spec", None)
    return {**record, "skipped": False}


def _spec_dict(spec: PlantSpec) -> Dict[str, Any]:
    return {key: (str(value) if isinstance(value, Path) else value) for key, value in asdict(spec).items()}
