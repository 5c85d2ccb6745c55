"""One plant through the whole chain into ``OUT/<name>/``: the one function both the Ray and sequential paths run.

process-data (for images / video rows) -> train -> evaluate -> export the point cloud -> compare with the
truth (when given). The folder is written through :func:`staged_dir`, so it is either complete with its
``done.json`` record or absent; a failure leaves ``OUT/<name>/failed.json`` only (retried on a rerun).
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Dict, Optional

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
    from tomato_nerf.capture.command import ImagesCommand, VideoCommand

    command = ImagesCommand if spec.source_kind == "images" else VideoCommand
    command(data=spec.source, output_dir=work / "scene").run()
    return work / "scene"


def _chain(spec: PlantSpec, options: PlantOptions, work: Path) -> Dict[str, Any]:
    from tomato_nerf import workflow

    scene = _prepare_scene(spec, work)
    config = workflow.method_trainer_config(
        spec.method or options.method, scene, work / "runs", options.max_iterations,
        spec.budget_s or options.budget_s, options.rays_per_batch,
    )
    trained = workflow.train(config)
    metrics = workflow.evaluate(trained.config_path, work / "eval.json")
    method = spec.method or options.method
    cloud = workflow.export_point_cloud(  # only our methods output normals (as benchmarks/run_one.py decides)
        trained.config_path, work / "export", num_points=options.num_points, model_normals=method.startswith("tomato-nerf")
    )
    c2c_mean_mm = None
    if spec.truth is not None:
        accuracy = workflow.cloud_accuracy(cloud, spec.truth, work / "compare", sor_neighbors=20)
        c2c_mean_mm = float(accuracy["pred_to_ref"]["mean"])
    return {"steps": trained.steps, "psnr": metrics.get("psnr"), "c2c_mean_mm": c2c_mean_mm,
            "method": spec.method or options.method}


def run_plant(spec: PlantSpec, options: PlantOptions, output_dir: Path) -> Dict[str, Any]:
    """Run one plant (or skip it when ``OUT/<name>/done.json`` exists) and return its summary record.

    Never raises for a plant's own failure: the record says ``failed`` with the one-line reason.
    """
    target = Path(output_dir) / spec.name
    earlier = finished_record(target)
    if earlier is not None:
        return {**earlier, "skipped": True}
    for stale in Path(output_dir).glob(f".{spec.name}.partial-*"):  # a killed worker's staging folder
        shutil.rmtree(stale, ignore_errors=True)
    start = time.perf_counter()
    record: Dict[str, Any] = {"name": spec.name, "status": "done", "reason": "", "steps": None, "psnr": None,
                              "c2c_mean_mm": None, "method": spec.method or options.method}
    try:
        with staged_dir(target) as work:
            record.update(_chain(spec, options, work))
            record["seconds"] = round(time.perf_counter() - start, 1)
            (work / DONE_NAME).write_text(json.dumps({**record, "spec": _spec_dict(spec)}, indent=1))
            from tomato_nerf.workflow import retarget_run_configs

            retarget_run_configs(work, target)  # ns-viewer / ns-export --load-config on the moved run
    except (Exception, SystemExit) as error:  # a plant's failure (nerfstudio's sys.exit too) is its record; Ctrl-C stops all
        record.update(status="failed", reason=one_line_reason(error), seconds=round(time.perf_counter() - start, 1))
        with staged_dir(target) as failed:
            (failed / FAILED_NAME).write_text(json.dumps({**record, "spec": _spec_dict(spec)}, indent=1))
    return {**record, "skipped": False}


def _spec_dict(spec: PlantSpec) -> Dict[str, Any]:
    return {key: (str(value) if isinstance(value, Path) else value) for key, value in asdict(spec).items()}
