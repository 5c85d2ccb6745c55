"""Our Trainer: nerfstudio's, with checkpoints that load under torch's weights-only default and survive a
kill, a stop on NaN, and a wall-clock budget. The training step itself is nerfstudio's
(``Trainer.train_iteration``: gradient accumulation, gradient logging and the grad scaler included).

* Checkpoints hold only tensors and plain Python values. nerfstudio's schedulers compute learning rates
  with numpy, so scheduler and optimiser state holds numpy scalars, which ``torch.load(weights_only=True)``
  (torch >= 2.6's default in ``ns-eval``/``ns-export``/``ns-viewer``/resume) rejects (nerfstudio issue
  #3683). :func:`plain_state` turns them into Python numbers at save time, so nothing is allow-listed.
* nerfstudio writes ``step-N.ckpt`` in place: a kill during ``torch.save`` leaves a truncated file that
  ``--load-dir`` then picks as "latest". :meth:`TomatoTrainer.save_checkpoint` writes it through
  :func:`tomato_nerf.staging.staged_file` (fsync, then rename), so the folder only holds complete checkpoints.
* A NaN/inf loss term or gradient stops training with one message naming the term (or the parameter)
  and the step, before the optimiser touches the weights, so the last checkpoint stays good; with
  ``skip_nonfinite_steps`` the step is skipped and counted instead. The check sits where nerfstudio
  steps the optimisers (:class:`GuardedOptimizers`): one host sync per step for all gradients (a NaN loss
  term makes its gradients NaN); only when it fails are the terms and parameters looked at one by one.
* ``max_train_seconds`` stops training after a wall-clock budget (a training callback, one clock read a step).
* :attr:`TomatoTrainer.last_step` holds the latest step's loss, loss terms and metrics, and
  :attr:`TomatoTrainer.train_started_at` when the loop began, for training callbacks that observe the run
  (:func:`tomato_nerf.workflow.train`'s ``step_callback``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Literal, NamedTuple, Optional, Type

import numpy as np
import torch
from torch.amp.grad_scaler import GradScaler

from nerfstudio.engine.callbacks import TrainingCallback, TrainingCallbackLocation
from nerfstudio.engine.optimizers import Optimizers
from nerfstudio.engine.trainer import Trainer, TrainerConfig
from nerfstudio.utils.rich_utils import CONSOLE

from tomato_nerf.errors import TrainingDiverged, nerfstudio_boundary
from tomato_nerf.staging import staged_file

__all__ = ["GuardedOptimizers", "TomatoTrainer", "TomatoTrainerConfig", "TrainStep", "TrainingDiverged", "plain_state"]


def plain_state(value: Any) -> Any:
    """``value`` (a state dict) with numpy scalars as Python numbers and numpy arrays as tensors, so
    ``torch.load(weights_only=True)`` reads it with nothing allow-listed."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return torch.from_numpy(value)
    if isinstance(value, dict):
        return {key: plain_state(item) for key, item in value.items()}
    if type(value) in (list, tuple):
        return type(value)(plain_state(item) for item in value)
    return value


class TrainStep(NamedTuple):
    """What one training step returned (``Trainer.train_iteration``): the summed loss, its terms, the metrics."""

    loss: torch.Tensor
    loss_dict: Dict[str, torch.Tensor]
    metrics_dict: Dict[str, Any]


class GuardedOptimizers(Optimizers):
    """nerfstudio's Optimizers whose step first checks every gradient it is about to apply.

    One host sync for all of them (the max-abs norm over every gradient is finite iff each entry is;
    unlike the 2-norm it cannot overflow). Non-finite: no optimiser and no scheduler steps, and
    :attr:`nonfinite` says so. Under a grad scaler (mixed precision) inf gradients are also what an fp16
    overflow looks like: the scaler's own step then skips the update and lowers its scale.
    """

    nonfinite: bool = False

    def optimizer_scaler_step_some(self, grad_scaler: GradScaler, param_groups: List[str]) -> None:
        grads = [p.grad for group in param_groups for p in self.parameters[group] if p.grad is not None]
        self.nonfinite = bool(grads) and not bool(torch.isfinite(torch.nn.utils.get_total_norm(grads, math.inf)))
        if self.nonfinite and not grad_scaler.is_enabled():
            return
        super().optimizer_scaler_step_some(grad_scaler, param_groups)

    def optimizer_scaler_step_all(self, grad_scaler: GradScaler) -> None:
        self.optimizer_scaler_step_some(grad_scaler, list(self.optimizers))

    def scheduler_step_all(self, step: int) -> None:
        if not self.nonfinite:  # a skipped step does not advance the learning-rate schedule
            super().scheduler_step_all(step)


class TomatoTrainer(Trainer):
    """nerfstudio's Trainer with atomic checkpoints, a NaN guard and an optional time budget."""

    config: "TomatoTrainerConfig"
    optimizers: GuardedOptimizers
    skipped_steps: int = 0
    train_started_at: float = 0.0
    """``time.perf_counter()`` when :meth:`train` began (the time budget counts from it)."""
    last_step: Optional[TrainStep] = None
    """The latest step's outputs (None before the first); a skipped non-finite step's are zeroed."""

    @nerfstudio_boundary
    def setup(self, test_mode: Literal["test", "val", "inference"] = "val") -> None:
        super().setup(test_mode=test_mode)
        if self.config.max_train_seconds is not None:
            where = [TrainingCallbackLocation.AFTER_TRAIN_ITERATION]
            self.callbacks.append(TrainingCallback(where, self._stop_at_budget))

    def setup_optimizers(self) -> GuardedOptimizers:
        return GuardedOptimizers(self.config.optimizers.copy(), self.pipeline.get_param_groups())

    @nerfstudio_boundary
    def train(self) -> None:
        self.train_started_at = time.perf_counter()
        super().train()

    def _stop_at_budget(self, step: int) -> None:
        budget = self.config.max_train_seconds
        if budget is not None and time.perf_counter() - self.train_started_at >= budget:
            CONSOLE.print(f"time budget of {budget:.0f} s reached at step {step}: stopping")
            self.stop_training = True

    def train_iteration(self, step: int):
        """nerfstudio's step; when the optimisers refused non-finite gradients, name the culprit."""
        loss, loss_dict, metrics_dict = super().train_iteration(step)
        if self.optimizers.nonfinite:
            problem = self._nonfinite_problem(loss_dict)
            if problem is not None:
                loss, loss_dict, metrics_dict = self._on_nonfinite(step, problem, loss, loss_dict, metrics_dict)
        self.last_step = TrainStep(loss, loss_dict, metrics_dict)
        return loss, loss_dict, metrics_dict

    def _nonfinite_problem(self, loss_dict: Dict[str, torch.Tensor]) -> Optional[str]:
        """Which loss term, else which parameter's gradient, is not finite (None: an fp16 overflow)."""
        for name, value in loss_dict.items():
            if not bool(torch.isfinite(value).all()):
                return f"loss term '{name}' is {value.item() if value.numel() == 1 else 'not finite'}"
        if self.mixed_precision:
            return None  # finite losses, inf fp16 gradients: the scaler skipped the step and lowered its scale
        for name, param in self.pipeline.model.named_parameters():
            if param.grad is not None and not bool(torch.isfinite(param.grad).all()):
                return f"gradient of '{name}' is not finite"
        return "a gradient outside the model is not finite"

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
            f"training diverged at step {step}: {problem}; {kept}. "
            "Lower the learning rate or that loss's multiplier, or pass --skip-nonfinite-steps True."
        )

    def save_checkpoint(self, step: int) -> None:
        """nerfstudio's checkpoint, in plain values, written atomically (an error or Ctrl-C mid-save leaves
        the previous checkpoint the latest)."""
        final_path: Path = self.checkpoint_dir / f"step-{step:09d}.ckpt"
        pipeline = self.pipeline.module if hasattr(self.pipeline, "module") else self.pipeline
        state = {
            "step": step,
            "pipeline": pipeline.state_dict(),
            "optimizers": plain_state({k: v.state_dict() for (k, v) in self.optimizers.optimizers.items()}),
            "schedulers": plain_state({k: v.state_dict() for (k, v) in self.optimizers.schedulers.items()}),
            "scalers": plain_state(self.grad_scaler.state_dict()),
        }
        # Staged outside checkpoint_dir: nerfstudio's --load-dir parses the step out of every name in it.
        with staged_file(final_path, staging_dir=self.checkpoint_dir.parent) as temporary, open(temporary, "wb") as handle:
            torch.save(state, handle)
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

    @nerfstudio_boundary
    def save_config(self) -> None:
        """``ns-train`` calls this before anything else is written: check the output folder and the scene (a bad
        input ends in one line, :class:`InputError`, and leaves no half-made run folder), decide the scene model
        once (:func:`~tomato_nerf.data.multiscale_datamanager.store_scene_model`), then write config.yml with it,
        so ns-eval / ns-export / ns-viewer read the scene model instead of re-deriving it from the training data."""
        from tomato_nerf.data.multiscale_datamanager import TomatoDataManagerConfig, store_scene_model
        from tomato_nerf.checks.before_training import validate_training_inputs

        validate_training_inputs(self)
        if isinstance(self.pipeline.datamanager, TomatoDataManagerConfig):
            store_scene_model(self.pipeline.datamanager)
        super().save_config()


def as_tomato_trainer_config(config: TrainerConfig) -> TomatoTrainerConfig:
    """Any method's TrainerConfig (e.g. nerfacto's) run by our trainer: same fields, our guarantees."""
    from dataclasses import fields

    values = {f.name: getattr(config, f.name) for f in fields(TrainerConfig) if f.name != "_target"}
    return TomatoTrainerConfig(**values)
