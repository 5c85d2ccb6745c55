"""Our Trainer: checkpoints that survive torch >= 2.6 and a kill, a stop on NaN, a wall-clock budget.

* torch >= 2.6 loads with ``weights_only=True``; nerfstudio's checkpoints hold numpy scalars (scheduler
  state), which that loader rejects (nerfstudio issue #3683). Every ``ns-*`` command imports the
  registered plugins first, so allow-listing those numpy types when our method configs are imported lets
  ``ns-eval``/``ns-export``/``ns-viewer``/resume load our checkpoints with no environment variable.
* nerfstudio writes ``step-N.ckpt`` in place: a kill during ``torch.save`` leaves a truncated file that
  ``--load-dir`` then picks as "latest". :class:`AtomicCheckpointTrainer` writes to a temporary file and
  renames it (atomic on POSIX), so the folder only ever holds complete checkpoints.
* A NaN/inf in a loss term or a gradient stops training with one message naming the term (or the
  parameter) and the step, before the optimiser touches the weights, so the last checkpoint stays good;
  with ``skip_nonfinite_steps`` the step is skipped and counted instead.
* ``max_train_seconds`` stops training after a wall-clock budget (benchmarks compare methods at equal time).
"""

from __future__ import annotations

import functools
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Type

import numpy as np
import torch

from nerfstudio.engine.trainer import Trainer, TrainerConfig
from nerfstudio.utils.rich_utils import CONSOLE


class TrainingDiverged(SystemExit):
    """A loss or gradient became NaN/inf. A SystemExit, so ``ns-train`` prints the message, not a traceback."""


def allow_numpy_in_checkpoints() -> None:
    """Allow-list the numpy types nerfstudio checkpoints contain for torch's weights-only unpickler."""
    add_safe_globals = getattr(torch.serialization, "add_safe_globals", None)
    if add_safe_globals is None:  # torch < 2.4 has no weights-only default to work around
        return
    try:  # numpy >= 2 pickles scalars as numpy._core.multiarray.scalar, numpy 1.x as numpy.core...
        from numpy._core import multiarray
    except ImportError:
        from numpy.core import multiarray
    dtype_classes = [type(np.dtype(name)) for name in ("float64", "float32", "int64", "int32", "bool")]
    add_safe_globals([multiarray.scalar, multiarray._reconstruct, np.ndarray, np.dtype, *dtype_classes])


class TomatoTrainer(Trainer):
    """nerfstudio's Trainer with atomic checkpoints, a NaN guard and an optional time budget."""

    config: "TomatoTrainerConfig"
    skipped_steps: int = 0
    _train_started_at: Optional[float] = None

    def train_iteration(self, step: int):
        """As nerfstudio's, but nothing non-finite ever reaches the optimiser."""
        if self._train_started_at is None:
            self._train_started_at = time.perf_counter()
        self.optimizers.zero_grad_all()
        device_type = "cpu" if self.device.split(":")[0] in ("cpu", "mps") else "cuda"
        with torch.autocast(device_type=device_type, enabled=self.mixed_precision):
            _, loss_dict, metrics_dict = self.pipeline.get_train_loss_dict(step=step)
            loss = functools.reduce(torch.add, loss_dict.values())
        problem = next((f"loss term '{k}' is {v.item()}" for k, v in loss_dict.items() if not torch.isfinite(v)), None)
        if problem is None:
            self.grad_scaler.scale(loss).backward()  # type: ignore[union-attr]
            if not self.mixed_precision:  # with AMP the scaler itself skips steps with inf gradients
                problem = next(
                    (
                        f"gradient of '{name}' is not finite"
                        for name, param in self.pipeline.model.named_parameters()
                        if param.grad is not None and not torch.isfinite(param.grad).all()
                    ),
                    None,
                )
        if problem is not None:
            return self._on_nonfinite(step, problem, loss, loss_dict, metrics_dict)
        self.optimizers.optimizer_scaler_step_all(self.grad_scaler)
        scale = self.grad_scaler.get_scale()
        self.grad_scaler.update()
        if scale <= self.grad_scaler.get_scale():
            self.optimizers.scheduler_step_all(step)
        budget = self.config.max_train_seconds
        if budget is not None and time.perf_counter() - self._train_started_at >= budget:
            CONSOLE.print(f"time budget of {budget:.0f} s reached at step {step}: stopping")
            self.stop_training = True
        return loss, loss_dict, metrics_dict

    def _on_nonfinite(self, step: int, problem: str, loss, loss_dict, metrics_dict):
        self.optimizers.zero_grad_all()
        if self.config.skip_nonfinite_steps:
            self.skipped_steps += 1
            CONSOLE.print(f"step {step}: {problem}; step skipped ({self.skipped_steps} so far)")
            finite = {k: torch.nan_to_num(v.detach(), nan=0.0, posinf=0.0, neginf=0.0) for k, v in loss_dict.items()}
            return torch.nan_to_num(loss.detach(), nan=0.0), finite, metrics_dict
        last = sorted(self.checkpoint_dir.glob("step-*.ckpt"))
        kept = f"last good checkpoint: {last[-1]}" if last else "no checkpoint was saved before it"
        raise TrainingDiverged(
            f"error: training diverged at step {step}: {problem}; {kept}. "
            "Lower the learning rate or that loss's multiplier, or pass --skip-nonfinite-steps True."
        )

    def save_checkpoint(self, step: int) -> None:
        self.checkpoint_dir.mkdir(parents=True, exist_ok=True)
        final_path: Path = self.checkpoint_dir / f"step-{step:09d}.ckpt"
        # Outside checkpoint_dir: nerfstudio's --load-dir parses the step out of every name in that folder.
        temporary_path = self.checkpoint_dir.parent / f".partial-step-{step:09d}.ckpt.tmp"
        pipeline = self.pipeline.module if hasattr(self.pipeline, "module") else self.pipeline
        state = {
            "step": step,
            "pipeline": pipeline.state_dict(),
            "optimizers": {k: v.state_dict() for (k, v) in self.optimizers.optimizers.items()},
            "schedulers": {k: v.state_dict() for (k, v) in self.optimizers.schedulers.items()},
            "scalers": self.grad_scaler.state_dict(),
        }
        try:
            with open(temporary_path, "wb") as handle:
                torch.save(state, handle)
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(temporary_path, final_path)
        except BaseException:  # an error or Ctrl-C mid-save: the previous checkpoint stays the latest
            temporary_path.unlink(missing_ok=True)
            raise
        if self.config.save_only_latest_checkpoint:
            for old in self.checkpoint_dir.glob("step-*.ckpt"):
                if old != final_path:
                    old.unlink()


@dataclass
class TomatoTrainerConfig(TrainerConfig):
    """TrainerConfig of :class:`TomatoTrainer`."""

    _target: Type = field(default_factory=lambda: TomatoTrainer)
    skip_nonfinite_steps: bool = False
    """On a NaN/inf loss or gradient: skip the step and count it, instead of stopping with an error."""
    max_train_seconds: Optional[float] = None
    """Stop training after this much wall-clock time (None: run max_num_iterations)."""

    def save_config(self) -> None:
        """Check the output folder and the scene first: ``ns-train`` calls this before anything else is
        written, so a bad input ends in one line (:class:`InputError`) and leaves no half-made run folder."""
        from tomato_nerf.validation import validate_training_inputs

        validate_training_inputs(self)
        super().save_config()


def as_tomato_trainer_config(config: TrainerConfig) -> TomatoTrainerConfig:
    """Any method's TrainerConfig (e.g. nerfacto's) run by our trainer: same fields, our guarantees."""
    from dataclasses import fields

    values = {f.name: getattr(config, f.name) for f in fields(TrainerConfig) if f.name != "_target"}
    return TomatoTrainerConfig(**values)
