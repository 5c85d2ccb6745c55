"""Training killed at any moment resumes from its last checkpoint; a NaN stops (or skips) with its name.

* a real ``ns-train tiny-nerf`` is SIGKILLed at a random moment after its 4th checkpoint, then resumed
  with ``--load-dir``: it continues at the last checkpoint's step + 1, having lost at most
  ``steps_per_save`` steps, and every file in the checkpoint folder is a complete checkpoint;
* a kill during ``torch.save`` (simulated in-process) leaves the previous checkpoint the latest, intact;
* a NaN loss term / gradient stops training naming the term and the step, after keeping the last good
  checkpoint; with ``skip_nonfinite_steps`` those steps are skipped and counted;
* a checkpoint loads with ``torch.load(weights_only=True)`` in an interpreter that never imported tomato_nerf.
"""

from __future__ import annotations

import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace
from typing import List

import pytest
import torch

from tests.conftest import ns_command
from tomato_nerf.trainer import TomatoTrainer, TrainingDiverged

STEPS_PER_SAVE = 5
KILL_AFTER_STEP = 20
SMALL_TINY_NERF = [
    "--pipeline.datamanager.train-num-rays-per-batch", "64",
    "--pipeline.model.num-layers", "2", "--pipeline.model.layer-width", "32", "--pipeline.model.num-samples", "16",
]
STEP_ROW = re.compile(r"(?:\x1b\[[0-9;]*[A-Za-z])*\s*(\d+) \(\d+\.\d+%\)")
"""A row of nerfstudio's terminal step table: ``123 (0.01%)  ...``."""


def ns_train_tiny(scene: Path, output: Path, timestamp: str, *extra: str) -> List[str]:
    return [
        ns_command("ns-train"), "tiny-nerf", "--data", str(scene), "--output-dir", str(output),
        "--experiment-name", "exp", "--timestamp", timestamp, "--vis", "tensorboard",
        "--machine.device-type", "cpu", "--steps-per-save", str(STEPS_PER_SAVE),
        "--steps-per-eval-batch", "1000000", "--steps-per-eval-image", "1000000",
        "--logging.steps-per-log", "1", *SMALL_TINY_NERF, *extra,
    ]


def checkpoint_steps(folder: Path) -> List[int]:
    return sorted(int(p.name[5:-5]) for p in folder.glob("step-*.ckpt")) if folder.exists() else []


def assert_only_complete_checkpoints(folder: Path) -> None:
    """Every file in the folder is step-N.ckpt and loads, holding step N (what --load-dir relies on)."""
    names = sorted(os.listdir(folder))
    assert names and all(re.fullmatch(r"step-\d{9}\.ckpt", name) for name in names), names
    for name in names:
        state = torch.load(folder / name, map_location="cpu", weights_only=True)
        assert state["step"] == int(name[5:-5]) and "pipeline" in state and "optimizers" in state


def printed_steps(log: str) -> List[int]:
    return [int(match.group(1)) for line in log.splitlines() if (match := STEP_ROW.match(line))]


def test_sigkill_at_a_random_moment_then_load_dir_continues_from_the_last_checkpoint(tiny_plant_scene, tmp_path):
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "OMP_NUM_THREADS": "1"}
    log_path = tmp_path / "killed.log"
    checkpoints = tmp_path / "runs" / "exp" / "tiny-nerf" / "killed" / "nerfstudio_models"
    with open(log_path, "w") as log:
        process = subprocess.Popen(
            ns_train_tiny(tiny_plant_scene, tmp_path / "runs", "killed", "--max-num-iterations", "1000000"),
            stdout=log, stderr=subprocess.STDOUT, env=env,
        )
        try:
            deadline = time.monotonic() + 180
            while not any(step >= KILL_AFTER_STEP for step in checkpoint_steps(checkpoints)):
                assert process.poll() is None, log_path.read_text()[-3000:]
                assert time.monotonic() < deadline, "no checkpoint within 180 s"
                time.sleep(0.005)
            time.sleep(random.Random().uniform(0.0, 0.1))  # ~0-10 steps later: mid-step or mid-save
            os.kill(process.pid, signal.SIGKILL)
            process.wait(timeout=30)
        finally:
            if process.poll() is None:
                os.kill(process.pid, signal.SIGKILL)
                process.wait()
    assert process.returncode == -signal.SIGKILL
    assert_only_complete_checkpoints(checkpoints)
    last = checkpoint_steps(checkpoints)[-1]
    reached = max(printed_steps(log_path.read_text()))
    assert reached - last <= STEPS_PER_SAVE, (reached, last)

    resumed = subprocess.run(
        ns_train_tiny(tiny_plant_scene, tmp_path / "runs", "resumed", "--max-num-iterations", "3",
                      "--load-dir", str(checkpoints)),
        capture_output=True, text=True, env=env, timeout=240,
    )
    assert resumed.returncode == 0, resumed.stdout[-3000:] + resumed.stderr[-3000:]
    unwrapped = "".join(resumed.stdout.split())  # rich wraps long paths at the console width
    assert f"DoneloadingNerfstudiocheckpointfrom{checkpoints}/step-{last:09d}.ckpt" in unwrapped
    assert printed_steps(resumed.stdout)[0] == last + 1
    resumed_dir = tmp_path / "runs" / "exp" / "tiny-nerf" / "resumed" / "nerfstudio_models"
    assert checkpoint_steps(resumed_dir) == [last + 3]
    assert_only_complete_checkpoints(resumed_dir)


# ------------------------------------------------------------------------------------------ in-process
def bare_trainer(tmp_path: Path, save_only_latest: bool = True) -> TomatoTrainer:
    """A TomatoTrainer with just what save_checkpoint touches: a small model, its Adam, a scaler."""
    trainer = TomatoTrainer.__new__(TomatoTrainer)
    model = torch.nn.Linear(4, 3)
    adam = torch.optim.Adam(model.parameters(), lr=1e-2)
    trainer.pipeline = model
    trainer.optimizers = SimpleNamespace(optimizers={"fields": adam}, schedulers={})
    trainer.grad_scaler = torch.amp.GradScaler("cpu", enabled=False)
    trainer.config = SimpleNamespace(save_only_latest_checkpoint=save_only_latest)
    trainer.checkpoint_dir = tmp_path / "run" / "nerfstudio_models"
    return trainer


@pytest.mark.parametrize("save_only_latest", [True, False])
def test_a_kill_during_save_leaves_the_previous_checkpoint_intact(tmp_path, monkeypatch, save_only_latest):
    trainer = bare_trainer(tmp_path, save_only_latest)
    trainer.save_checkpoint(5)
    good = {k: v.clone() for k, v in trainer.pipeline.state_dict().items()}
    with torch.no_grad():
        trainer.pipeline.weight.add_(1.0)

    real_save = torch.save

    def dies_halfway(state, handle, *args, **kwargs):
        handle.write(b"PK\x03\x04 half a zip archive")  # what a kill mid-write leaves behind
        raise KeyboardInterrupt  # the interruption itself

    monkeypatch.setattr(torch, "save", dies_halfway)
    with pytest.raises(KeyboardInterrupt):
        trainer.save_checkpoint(10)
    monkeypatch.setattr(torch, "save", real_save)

    assert checkpoint_steps(trainer.checkpoint_dir) == [5]
    assert_only_complete_checkpoints(trainer.checkpoint_dir)
    state = torch.load(trainer.checkpoint_dir / "step-000000005.ckpt", map_location="cpu")
    assert all(torch.equal(state["pipeline"][k], v) for k, v in good.items())
    assert not list(trainer.checkpoint_dir.parent.glob(".*partial*")), "the partial file was left behind"


def test_a_naive_in_place_save_killed_midway_leaves_a_checkpoint_that_cannot_load(tmp_path):
    """Why the temp file + rename: nerfstudio's in-place torch.save truncated by a kill is 'latest' yet corrupt."""
    state = {"step": 10, "w": torch.zeros(1000)}
    path = tmp_path / "step-000000010.ckpt"
    torch.save(state, path)
    path.write_bytes(path.read_bytes()[:2000])
    with pytest.raises(Exception):
        torch.load(path, map_location="cpu")


@pytest.fixture()
def tiny_trainer_config(tiny_plant_scene, tmp_path):
    from tomato_nerf import workflow

    def make(steps: int, **overrides):
        config = workflow.method_trainer_config("tiny-nerf", tiny_plant_scene, tmp_path / "runs", max_iterations=steps)
        config.steps_per_save = 2
        config.pipeline.datamanager.train_num_rays_per_batch = 64
        config.pipeline.model.num_layers = 2
        config.pipeline.model.layer_width = 32
        config.pipeline.model.num_samples = 8
        for key, value in overrides.items():
            setattr(config, key, value)
        return config

    return make


def run_with_poison(config, poison, monkeypatch) -> TomatoTrainer:
    """Set up a TomatoTrainer from ``config`` whose model's loss dict passes through ``poison(step, losses)``."""
    torch.manual_seed(0)
    config.save_config()
    trainer = config.setup(local_rank=0, world_size=1)
    trainer.setup()
    model = trainer.pipeline.model
    real = model.get_loss_dict
    monkeypatch.setattr(model, "get_loss_dict", lambda *a, **k: poison(trainer.step, model, real(*a, **k)))
    return trainer


def nan_rgb_at(bad_steps):
    def poison(step, model, losses):
        if step in bad_steps:
            losses["rgb_loss"] = losses["rgb_loss"] * float("nan")
        return losses

    return poison


def test_nan_loss_stops_naming_the_term_and_the_step_and_keeps_the_last_good_checkpoint(tiny_trainer_config, monkeypatch):
    trainer = run_with_poison(tiny_trainer_config(10), nan_rgb_at({5}), monkeypatch)
    before = {k: v.clone() for k, v in trainer.pipeline.model.state_dict().items()}
    with pytest.raises(TrainingDiverged) as raised:
        trainer.train()
    message = str(raised.value)
    assert "step 5" in message and "'rgb_loss'" in message and "nan" in message
    assert "step-000000004.ckpt" in message
    assert checkpoint_steps(trainer.checkpoint_dir) == [4]
    assert_only_complete_checkpoints(trainer.checkpoint_dir)
    # the weights are those after step 4: nothing of the NaN step reached the optimiser
    after = trainer.pipeline.model.state_dict()
    assert all(torch.isfinite(v).all() for v in after.values())
    saved = torch.load(trainer.checkpoint_dir / "step-000000004.ckpt", map_location="cpu")["pipeline"]
    assert set(saved) == {f"_model.{k}" for k in after}
    assert all(torch.equal(saved[f"_model.{k}"], v) for k, v in after.items())
    assert any(not torch.equal(before[k], after[k]) for k in before)  # steps 0-4 did train


def test_nan_gradient_stops_naming_the_parameter_and_the_step(tiny_trainer_config, monkeypatch):
    def poison(step, model, losses):
        if step == 3:  # finite value, NaN gradient: d sqrt(x)/dx = inf at 0, times 0
            first = next(model.field.parameters())
            losses["poisoned_loss"] = torch.sqrt(first.sum() * 0.0)
        return losses

    trainer = run_with_poison(tiny_trainer_config(10), poison, monkeypatch)
    with pytest.raises(TrainingDiverged, match=r"step 3: gradient of 'field\.[\w.]+' is not finite"):
        trainer.train()


def test_skip_nonfinite_steps_skips_and_counts(tiny_trainer_config, monkeypatch):
    trainer = run_with_poison(tiny_trainer_config(8, skip_nonfinite_steps=True), nan_rgb_at({2, 3, 6}), monkeypatch)
    trainer.train()
    assert trainer.skipped_steps == 3
    assert checkpoint_steps(trainer.checkpoint_dir) == [7]  # ran to the end
    assert all(torch.isfinite(v).all() for v in trainer.pipeline.model.state_dict().values())


FRESH_LOAD = """
import sys, torch
state = torch.load(sys.argv[1], map_location="cpu", weights_only=True)
assert not any(name.startswith("tomato_nerf") for name in sys.modules), "tomato_nerf was imported"
lrs = [group["lr"] for optimizer in state["optimizers"].values() for group in optimizer["param_groups"]]
print(state["step"], type(lrs[0]).__name__, sorted(state["schedulers"]))
"""


def test_a_checkpoint_loads_weights_only_where_tomato_nerf_was_never_imported(tiny_trainer_config, tmp_path):
    """Fails if the checkpoint holds numpy scalars (the schedulers' learning rates): torch's weights-only
    loader, used by ns-eval/ns-export/ns-viewer/resume, then needs an allow-list only our import installs."""
    config = tiny_trainer_config(3)
    torch.manual_seed(0)
    config.save_config()
    trainer = config.setup(local_rank=0, world_size=1)
    trainer.setup()
    trainer.train()
    assert trainer.optimizers.schedulers, "no scheduler: nothing numpy-valued to test"
    (path,) = trainer.checkpoint_dir.glob("step-*.ckpt")
    loaded = subprocess.run([sys.executable, "-c", FRESH_LOAD, str(path)], capture_output=True, text=True,
                            timeout=120, cwd=tmp_path)
    assert loaded.returncode == 0, loaded.stderr[-3000:]
    step, lr_type, schedulers = loaded.stdout.strip().split(maxsplit=2)
    assert int(step) == 2 and lr_type == "float" and schedulers == str(sorted(trainer.optimizers.schedulers))


def test_nerfstudio_step_options_gradient_accumulation_and_logging_take_effect(tiny_trainer_config):
    """Fails if the trainer runs its own copy of nerfstudio's step that drops these options (as it once did)."""
    config = tiny_trainer_config(4, gradient_accumulation_steps={"fields": 2}, log_gradients=True)
    torch.manual_seed(0)
    config.save_config()
    trainer = config.setup(local_rank=0, world_size=1)
    trainer.setup()
    params = trainer.optimizers.parameters["fields"]
    changed, logged = [], []
    for step in range(4):
        before = [p.detach().clone() for p in params]
        _, _, metrics = trainer.train_iteration(step)
        changed.append(any(not torch.equal(old, p) for old, p in zip(before, params)))
        logged.append("Gradients/Total" in metrics)
    assert changed == [False, True, False, True] and all(logged)


def test_real_ns_train_that_diverges_prints_one_line_and_exits_1(tiny_plant_scene, tmp_path):
    """ns-train calls TomatoTrainer.train: the boundary there turns TrainingDiverged into one line, exit 1
    (fails if it escapes as a traceback, or if the boundary swallows it and the run 'succeeds')."""
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "OMP_NUM_THREADS": "1"}
    run = subprocess.run(
        ns_train_tiny(tiny_plant_scene, tmp_path / "runs", "diverged", "--max-num-iterations", "30",
                      "--optimizers.fields.optimizer.lr", "1e20"),
        capture_output=True, text=True, env=env, timeout=240,
    )
    lines = [line for line in run.stderr.splitlines() if line.strip()]
    assert run.returncode == 1, run.stderr[-3000:]
    assert len(lines) == 1 and re.match(r"error: training diverged at step \d+: loss term '\w+' is nan", lines[0]), lines
    assert "Traceback" not in run.stdout + run.stderr
