"""Checkpoints that survive torch >= 2.6 and a kill at any moment.

* torch >= 2.6 loads with ``weights_only=True``; nerfstudio's checkpoints hold numpy scalars (scheduler
  state), which that loader rejects (nerfstudio issue #3683). Every ``ns-*`` command imports the
  registered plugins first, so allow-listing those numpy types when our method configs are imported lets
  ``ns-eval``/``ns-export``/``ns-viewer``/resume load our checkpoints with no environment variable.
* nerfstudio writes ``step-N.ckpt`` in place: a kill during ``torch.save`` leaves a truncated file that
  ``--load-dir`` then picks as "latest". :class:`AtomicCheckpointTrainer` writes to a temporary file and
  renames it (atomic on POSIX), so the folder only ever holds complete checkpoints.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Type

import numpy as np
import torch

from nerfstudio.engine.trainer import Trainer, TrainerConfig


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


class AtomicCheckpointTrainer(Trainer):
    """nerfstudio's Trainer, but checkpoints are written to a temporary file and renamed into place."""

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
        with open(temporary_path, "wb") as handle:
            torch.save(state, handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary_path, final_path)
        if self.config.save_only_latest_checkpoint:
            for old in self.checkpoint_dir.glob("step-*.ckpt"):
                if old != final_path:
                    old.unlink()


@dataclass
class TomatoTrainerConfig(TrainerConfig):
    """TrainerConfig whose trainer writes checkpoints atomically."""

    _target: Type = field(default_factory=lambda: AtomicCheckpointTrainer)
