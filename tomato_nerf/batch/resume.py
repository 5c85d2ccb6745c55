"""Picking up a plant whose worker was killed (or Ctrl-C'd): its work folder ``OUT/.<name>.resume/``.

A plant works in that hidden folder and moves it into ``OUT/<name>/`` only when complete. A kill leaves it
behind with the scene (written atomically by process-data) and the run's ``step-N.ckpt`` files (written
atomically by :class:`~tomato_nerf.trainer.TomatoTrainer`), so the rerun continues from the latest one through
nerfstudio's own ``load_dir`` / ``load_step``. The folder is only reused for the same manifest row and options
(``plant.json``); a plant that failed with an error starts over.
"""

from __future__ import annotations

import json
import re
import shutil
import time
from pathlib import Path
from typing import Any, Dict, Optional, Tuple

from tomato_nerf.trainer import TomatoTrainerConfig

IDENTITY_NAME = "plant.json"
TRAINING_NAME = "training.json"
TRAINED_NAME = "trained.json"
BOOKKEEPING = (IDENTITY_NAME, TRAINING_NAME, TRAINED_NAME)
_STEP = re.compile(r"^step-(\d+)\.ckpt$")


def work_dir(output_dir: Path, name: str) -> Path:
    return Path(output_dir) / f".{name}.resume"


def open_work_dir(work: Path, identity: Dict[str, Any]) -> bool:
    """Make ``work`` ready for this plant; True when an earlier attempt of the same row left it (resume)."""
    try:
        same = json.loads((work / IDENTITY_NAME).read_text()) == identity
    except (OSError, ValueError):
        same = False
    if work.exists() and not same:  # another row or other options under this name: their state is not ours
        shutil.rmtree(work)
    work.mkdir(parents=True, exist_ok=True)
    if not same:
        (work / IDENTITY_NAME).write_text(json.dumps(identity, indent=1))
    return same


def latest_checkpoint(runs: Path) -> Optional[Tuple[Path, int]]:
    """The run folder and step of the newest ``nerfstudio_models/step-N.ckpt`` under ``runs``, or None."""
    best: Optional[Tuple[Path, int]] = None
    for checkpoint in Path(runs).glob("*/*/*/nerfstudio_models/step-*.ckpt"):
        match = _STEP.match(checkpoint.name)
        if match and (best is None or int(match.group(1)) > best[1]):
            best = (checkpoint.parent.parent, int(match.group(1)))
    return best


def resume_training(config: TomatoTrainerConfig, work: Path, budget_s: Optional[float]) -> Optional[Tuple[int, float]]:
    """Point ``config`` at the latest checkpoint under ``work / runs`` (same run folder, ``load_dir``, the
    iterations and the time budget that are left); returns its step and the training seconds spent until it,
    or None to train from scratch.

    nerfstudio trains ``max_num_iterations`` steps after the loaded one, so ``N - (step + 1)`` are left; the
    budget left is ``budget - (time spent training up to that checkpoint)``, from :data:`TRAINING_NAME`. A result
    of 0 iterations left means the training had finished: the caller skips it.
    """
    found = latest_checkpoint(work / "runs")
    if found is None:
        return None
    run_dir, step = found
    fresh, config.timestamp = config.timestamp, run_dir.name
    if config.get_base_dir().resolve() != run_dir.resolve():  # not this method's run
        config.timestamp = fresh
        return None
    config.load_dir = run_dir / config.relative_model_dir
    config.load_step = step
    config.max_num_iterations = max(config.max_num_iterations - (step + 1), 0)
    spent = training_seconds_until(work, run_dir, step)
    if budget_s is not None:
        config.max_train_seconds = max(budget_s - spent, 0.0)
    return step, spent


def start_training_clock(work: Path, spent_before_s: float) -> None:
    """Written as a training (first or resumed) starts: when, and how much training time came before it."""
    (work / TRAINING_NAME).write_text(json.dumps({"started_at": time.time(), "spent_before_s": spent_before_s}))


def training_seconds_until(work: Path, run_dir: Path, step: int) -> float:
    """Training time spent up to checkpoint ``step``: the sessions before plus that checkpoint's mtime minus the
    last session's start (the steps after it are lost with the worker, so their time does not count)."""
    try:
        clock = json.loads((work / TRAINING_NAME).read_text())
        saved = (run_dir / "nerfstudio_models" / f"step-{step:09d}.ckpt").stat().st_mtime
        return float(clock["spent_before_s"]) + max(saved - float(clock["started_at"]), 0.0)
    except (OSError, ValueError, KeyError):
        return 0.0


def restore_run_config(config_path: Path, original: Dict[str, Any]) -> None:
    """The resumed run's config.yml as the whole training's: its iterations and budget, no load_dir (ns-train
    --load-config on it, or a reader, sees the plant's settings rather than what was left after the kill)."""
    import yaml

    config = yaml.load(config_path.read_text(), Loader=yaml.Loader)  # nerfstudio's own format
    for key, value in {**original, "load_dir": None, "load_step": None}.items():
        setattr(config, key, value)
    config_path.write_text(yaml.dump(config), "utf8")
