"""The main job as plain functions: train -> evaluate -> export the point cloud -> compare with the truth.

Used by ``tomato-nerf demo`` and by the benchmarks; each step goes through nerfstudio's own machinery
(Trainer, eval_setup, ExportPointCloud) so what is measured is what ``ns-train`` / ``ns-eval`` /
``ns-export`` give a user.
"""

from __future__ import annotations

import copy
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, Optional

from nerfstudio.engine.trainer import TrainerConfig

from tomato_nerf.trainer import TomatoTrainer, TomatoTrainerConfig, as_tomato_trainer_config

StepCallback = Callable[[int, TomatoTrainer], None]
"""``step_callback(step, trainer)`` of :func:`train`: called after every training step."""


@dataclass
class TrainResult:
    """What :func:`train` did: where the run's config is, how many steps, how long."""

    config_path: Path
    steps: int
    seconds: float
    """the whole call: config, set-up and training"""
    skipped_steps: int = 0
    peak_rss_mib: float = 0.0
    setup_seconds: float = 0.0
    """saving the config and ``Trainer.setup`` (data loading, model building)"""
    train_seconds: float = 0.0
    """``Trainer.train`` alone (the time budget's clock)"""


def peak_rss_mib() -> float:
    """Peak resident memory of this process so far (ru_maxrss is in KiB on Linux)."""
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def method_trainer_config(
    method: str,
    data: Path,
    output_dir: Path,
    max_iterations: Optional[int] = None,
    max_seconds: Optional[float] = None,
    rays_per_batch: Optional[int] = None,
) -> TomatoTrainerConfig:
    """A copy of a registered method's config for an unattended run: no viewer, CPU if no GPU, our trainer.

    The registry's object is never changed (it is shared by every later lookup in this process).
    """
    import torch
    from nerfstudio.configs.method_configs import all_methods

    base: TrainerConfig = copy.deepcopy(all_methods[method])
    config = base if isinstance(base, TomatoTrainerConfig) else as_tomato_trainer_config(base)
    config.pipeline.datamanager.data = Path(data)
    config.output_dir = Path(output_dir)
    config.vis = "tensorboard"
    config.machine.device_type = "cuda" if torch.cuda.is_available() else "cpu"
    config.max_train_seconds = max_seconds
    if max_iterations is not None:
        config.max_num_iterations = max_iterations
        config.steps_per_save = min(config.steps_per_save, max(max_iterations, 1))
    if rays_per_batch is not None:
        config.pipeline.datamanager.train_num_rays_per_batch = rays_per_batch
    config.steps_per_eval_image = 1_000_000  # evaluation is done once, at the end, by evaluate()
    config.steps_per_eval_batch = 1_000_000
    config.steps_per_eval_all_images = 1_000_000
    config.set_timestamp()
    return config


def seed_everything(seed: int) -> None:
    """Python's, numpy's and torch's generators, as ``ns-train`` seeds them before training (nerfstudio's own
    helper for it is private)."""
    import random

    import numpy as np
    import torch

    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def retarget_run_configs(staging: Path, target: Path) -> None:
    """Every nerfstudio run ``config.yml`` under ``staging`` rewritten to name ``target`` where it named ``staging``.

    For runs trained inside :func:`tomato_nerf.staging.staged_dir`: config.yml holds absolute paths (output_dir,
    the scene's data) as pathlib objects, so ``ns-viewer`` / ``ns-export --load-config`` on the moved run would look
    in the staging folder. Call it last, inside the ``with`` block.
    """
    import dataclasses

    import yaml

    old, new = Path(staging).resolve(), Path(target).resolve()

    def moved(value):
        if isinstance(value, Path):
            return new / value.resolve().relative_to(old) if value.resolve().is_relative_to(old) else value
        if dataclasses.is_dataclass(value) and not isinstance(value, type) and not value.__dataclass_params__.frozen:
            for item in dataclasses.fields(value):  # (a frozen one, e.g. the SceneModel, holds no paths)
                setattr(value, item.name, moved(getattr(value, item.name)))
        elif isinstance(value, dict):
            return {key: moved(item) for key, item in value.items()}
        elif isinstance(value, (list, tuple)):
            return type(value)(moved(item) for item in value)
        return value

    for path in Path(staging).rglob("config.yml"):
        config = yaml.load(path.read_text(), Loader=yaml.Loader)  # nerfstudio's own format (eval_setup reads it so)
        path.write_text(yaml.dump(moved(config)), "utf8")


def close_nerfstudio_writers() -> None:
    """Close and forget nerfstudio's module-level event writers after a training: a second training in the same
    process (a Ray worker, a batch, the benchmarks) would otherwise still write to the first run's tensorboard file,
    which may have been moved (a staged output folder)."""
    import contextlib

    from nerfstudio.utils import writer

    for event_writer in writer.EVENT_WRITERS:
        with contextlib.suppress(Exception):
            event_writer.tb_writer.close()
    writer.EVENT_WRITERS.clear()
    writer.EVENT_STORAGE.clear()
    writer.GLOBAL_BUFFER.clear()


def train(config: TomatoTrainerConfig, step_callback: Optional[StepCallback] = None) -> TrainResult:
    """Run nerfstudio's training loop in this process, seeded as ns-train seeds it; returns where the config was saved.

    Args:
        config: the run, e.g. from :func:`method_trainer_config` (any TrainerConfig of our trainer).
        step_callback: called as ``step_callback(step, trainer)`` after every step, as one of nerfstudio's
            training callbacks, after the time budget's check (``trainer.stop_training`` is then set on the last
            step); ``trainer.last_step`` holds that step's loss, loss terms and metrics.

    nerfstudio's event writers are closed after, whatever happened (:func:`close_nerfstudio_writers`).
    """
    from nerfstudio.engine.callbacks import TrainingCallback, TrainingCallbackLocation

    seed_everything(config.machine.seed)
    start = time.perf_counter()
    config.save_config()
    trainer = config.setup(local_rank=0, world_size=1)
    try:
        trainer.setup()
        setup_seconds = time.perf_counter() - start
        if step_callback is not None:
            where = [TrainingCallbackLocation.AFTER_TRAIN_ITERATION]
            trainer.callbacks.append(TrainingCallback(where, lambda step: step_callback(step, trainer)))
        trainer.train()
        train_seconds = time.perf_counter() - trainer.train_started_at
    finally:
        close_nerfstudio_writers()
    return TrainResult(
        config_path=config.get_base_dir() / "config.yml",
        steps=int(trainer.step) + 1,
        seconds=time.perf_counter() - start,
        skipped_steps=getattr(trainer, "skipped_steps", 0),
        peak_rss_mib=peak_rss_mib(),
        setup_seconds=setup_seconds,
        train_seconds=train_seconds,
    )


def evaluate(config_path: Path, output_json: Optional[Path] = None) -> Dict[str, float]:
    """ns-eval in-process: mean metrics over the test images (over the four scales when multiscale). A model
    that is not ours (nerfacto) is scored by rendering its test views once with our metric functions, so its
    rows carry the plant / background metrics too (:mod:`tomato_nerf.metrics.rendered_eval`)."""
    from nerfstudio.utils.eval_utils import eval_setup

    from tomato_nerf.metrics.rendered_eval import rendered_image_metrics

    _, pipeline, _, _ = eval_setup(config_path, test_mode="test")
    if type(pipeline.model).__module__.startswith("tomato_nerf."):
        metrics = pipeline.get_average_eval_image_metrics(get_std=False)
    else:
        metrics = rendered_image_metrics(pipeline)
    metrics = {k: float(v) for k, v in metrics.items()}
    if output_json is not None:
        output_json.write_text(json.dumps(metrics, indent=1))
    return metrics


def export_point_cloud(
    config_path: Path, output_dir: Path, num_points: int = 200_000, model_normals: bool = True
) -> Path:
    """ns-export pointcloud in the input poses' frame (--save-world-frame True); normals from the model's
    ``normals`` output, or from open3d for models without one (tiny-nerf, nerfacto)."""
    from nerfstudio.scripts.exporter import ExportPointCloud

    ExportPointCloud(
        load_config=config_path,
        output_dir=output_dir,
        num_points=num_points,
        save_world_frame=True,
        num_rays_per_batch=16384,
        normal_method="model_output" if model_normals else "open3d",
    ).main()
    return output_dir / "point_cloud.ply"


def cloud_accuracy(point_cloud: Path, truth: Path, output_dir: Path, sor_neighbors: int = 50) -> Dict[str, object]:
    """tomato-nerf compare, same frame (no alignment), metres: C2C prediction -> truth and back, F-scores."""
    from tomato_nerf.geometry import CompareOptions, compare_files

    options = CompareOptions(align="none", units="m", sor_neighbors=sor_neighbors)
    result = compare_files(point_cloud, truth, output_dir=output_dir, options=options)
    return result.to_dict()
