"""Killing the Ray worker of a plant mid-training: that plant is recorded as failed, the rerun resumes it from
its last checkpoint and finishes it."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import time
from pathlib import Path

import pytest

from tests.conftest import ns_command

pytestmark = pytest.mark.slow


def _plant_workers(driver: int):
    import psutil

    found = []
    for process in psutil.Process(driver).children(recursive=True):
        try:
            if " ".join(process.cmdline()).startswith("ray::run_plant"):
                found.append(process)
        except psutil.Error:
            pass
    return found


def _checkpoints(out: Path):
    return sorted(out.glob(".plant.resume/runs/*/*/*/nerfstudio_models/step-*.ckpt"))


def _first_logged_steps(run_dir: Path):
    """The first step each tensorboard events file of the run logged (one file per training session)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    firsts = []
    for events in sorted(run_dir.glob("events.out.tfevents.*")):
        accumulator = EventAccumulator(str(events))
        accumulator.Reload()
        steps = [event.step for tag in accumulator.Tags()["scalars"] for event in accumulator.Scalars(tag)]
        firsts.append(min(steps) if steps else None)
    return firsts


ITERATIONS, STEPS_PER_SAVE = 20, 4


def test_killed_worker_fails_its_plant_and_the_rerun_resumes_it(tmp_path: Path):
    """Catches a lost task hanging the batch or ending it with a traceback, a killed plant counted as done
    (or its staging folder taken for output), a rerun that trains from step 0 again (the checkpoint left by the
    killed worker ignored) or trains more than the plant's iterations, and a rerun that does not finish it."""
    pytest.importorskip("ray")
    pytest.importorskip("psutil")  # comes with ray
    from tomato_nerf.synth import make_scene

    make_scene(tmp_path / "scene", views=16, res=32, supersample=1, gt_points=2000, seed=2)
    manifest = tmp_path / "plants.csv"
    manifest.write_text("name,scene\nplant,scene\n")
    out = tmp_path / "out"
    command = [ns_command("tomato-nerf"), "batch", str(manifest), "--output-dir", str(out), "--method", "tiny-nerf",
               "--max-iterations", str(ITERATIONS), "--steps-per-save", str(STEPS_PER_SAVE), "--rays-per-batch", "64",
               "--num-points", "500", "--engine", "ray", "--parallel", "1", "--cpus-per-plant", "1"]
    driver = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 240
        while not _checkpoints(out) or not _plant_workers(driver.pid):
            assert driver.poll() is None and time.monotonic() < deadline, "the plant never saved a checkpoint"
            time.sleep(0.05)
        assert len((out / ".plant.running").read_text()) == 32  # the driver's "running" count reads this run's id
        for worker in _plant_workers(driver.pid):
            worker.send_signal(signal.SIGKILL)
        log, _ = driver.communicate(timeout=240)
    finally:
        if driver.poll() is None:
            driver.kill()
    assert driver.returncode == 0, log
    with open(out / "summary.csv", newline="") as handle:
        (row,) = list(csv.DictReader(handle))
    assert row["status"] == "failed" and row["reason"], row
    assert not (out / "plant").exists() and not (out / ".plant.running").exists()
    saved = int(_checkpoints(out)[-1].stem.split("-")[1])
    assert 0 < saved < ITERATIONS - 1 and saved % STEPS_PER_SAVE == 0, "killed after the training had ended"
    assert f"the rerun resumes from its checkpoint at step {saved}" in row["reason"]

    rerun = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    with open(out / "summary.csv", newline="") as handle:
        (row,) = list(csv.DictReader(handle))
    assert row["status"] == "done" and row["steps"] == str(ITERATIONS) and row["resumed_from_step"] == str(saved), row
    done = json.loads((out / "plant" / "done.json").read_text())
    assert done["resumed_from_step"] == saved and done["steps"] == ITERATIONS
    assert (out / "plant" / "export" / "point_cloud.ply").is_file() and (out / "plant" / "eval.json").is_file()
    (run_dir,) = [p.parent for p in (out / "plant" / "runs").rglob("config.yml")]  # one run, continued
    first_killed, first_resumed = _first_logged_steps(run_dir)
    assert first_killed == 0 and first_resumed > saved  # the second session started after the checkpoint
    (last,) = sorted((run_dir / "nerfstudio_models").glob("step-*.ckpt"))
    assert last.name == f"step-{ITERATIONS - 1:09d}.ckpt"
    import yaml

    config = yaml.load((run_dir / "config.yml").read_text(), Loader=yaml.Loader)
    assert config.max_num_iterations == ITERATIONS and config.load_dir is None  # the plant's settings, not the rest
    assert not list(out.glob(".plant.*"))  # no staging, work or running marker left
