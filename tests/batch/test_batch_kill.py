"""Killing the Ray worker of a plant mid-run: that plant is recorded as failed, the rerun finishes it."""

from __future__ import annotations

import csv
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


def test_killed_worker_fails_its_plant_and_the_rerun_finishes_it(tmp_path: Path):
    """Catches a lost task hanging the batch or ending it with a traceback, a killed plant counted as done
    (or its staging folder taken for output), and a rerun that does not finish it."""
    pytest.importorskip("ray")
    pytest.importorskip("psutil")  # comes with ray
    from tomato_nerf.synth import make_scene

    make_scene(tmp_path / "scene", views=16, res=32, supersample=1, gt_points=2000, seed=2)
    manifest = tmp_path / "plants.csv"
    manifest.write_text("name,scene\nplant,scene\n")
    out = tmp_path / "out"
    command = [ns_command("tomato-nerf"), "batch", str(manifest), "--output-dir", str(out), "--method", "tiny-nerf",
               "--max-iterations", "5", "--rays-per-batch", "64", "--num-points", "500", "--engine", "ray",
               "--parallel", "1", "--cpus-per-plant", "1"]
    driver = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 240
        while not list(out.glob(".plant.partial-*")) or not _plant_workers(driver.pid):
            assert driver.poll() is None and time.monotonic() < deadline, "the plant never started"
            time.sleep(0.2)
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
    assert not (out / "plant" / "done.json").exists()
    rerun = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    with open(out / "summary.csv", newline="") as handle:
        (row,) = list(csv.DictReader(handle))
    assert row["status"] == "done" and row["steps"] == "5", row
    assert not list(out.glob(".plant.partial-*"))
