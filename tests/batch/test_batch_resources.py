"""Sizing the plants' Ray tasks and the local instance; resuming arithmetic; the progress view's counts and ETA."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from tomato_nerf.batch import resources
from tomato_nerf.batch.resources import GIB, PlantRequest, fits_some_node, plan_local, plant_memory_gb, request_for


def test_memory_estimate_grows_with_pixels_and_method():
    """Catches an estimate below the measured peak, one that ignores the scene size, and an unknown method
    sized smaller than a measured one."""
    fast = plant_memory_gb("tomato-nerf-fast")
    assert fast == 3.5  # the measured peak, 2.48 GB (redesign_check.jsonl) x 1.25, rounded up to 0.5 GB
    assert plant_memory_gb("tomato-nerf-fast", 1.0) == fast  # smaller than the measured scene: the measured peak
    assert plant_memory_gb("tomato-nerf-fast", 1.64 + 10.0) == 6.0  # (2.48 + 0.21 x 10) x 1.25 = 5.7 -> 6.0
    assert plant_memory_gb("some-other-method") == plant_memory_gb("tomato-nerf-big") >= plant_memory_gb("nerfacto") - 1


def test_local_plan_fits_cores_and_memory():
    """Catches a plan that fits the cores but not the memory (or the GPUs), plants left without the spare cores,
    and a given --parallel ignored."""
    # 16 cores, 20 GB available (16 usable), 3 GB a plant: memory allows 5, cores 16 -> 5 plants with 3 cores each
    plan = plan_local(16, 20 * GIB, 0, 3.0)
    assert (plan.parallel, plan.cpus, plan.gpus, plan.limited_by) == (5, 3.0, 0.0, "memory")
    assert plan.num_cpus == 15 and plan.memory_bytes == int(20 * GIB * resources.USABLE_MEMORY_FRACTION)
    # the 2-core machine with plenty of memory: 2 plants on 1 core each (the faster of the two measured)
    assert (plan_local(2, 22 * GIB, 0, 3.0).parallel, plan_local(2, 22 * GIB, 0, 3.0).cpus) == (2, 1.0)
    # GPUs: one plant per GPU, the cores shared among them
    gpu = plan_local(16, 100 * GIB, 2, 3.0)
    assert (gpu.parallel, gpu.cpus, gpu.gpus, gpu.limited_by) == (2, 8.0, 1.0, "gpus")
    # too little memory for even one: still one plant (Ray gets the plant's memory, the log warns)
    tiny = plan_local(4, 1 * GIB, 0, 3.0)
    assert tiny.parallel == 1 and tiny.memory_bytes == 3 * GIB
    forced = plan_local(16, 20 * GIB, 0, 3.0, parallel=8)
    assert (forced.parallel, forced.cpus, forced.limited_by) == (8, 2.0, "--parallel")
    assert plan_local(16, 200 * GIB, 0, 3.0, cpus_per_plant=4).parallel == 4


def test_requests_capped_and_node_fit():
    """Catches a task asking for more memory than the local instance has (Ray would never schedule it) and a
    node-fit check that looks at one resource only."""
    assert request_for("tiny-nerf", None, 1, 0, memory_per_plant_gb=5.0).memory_bytes == 5 * GIB
    assert request_for("tiny-nerf", None, 1, 0, memory_per_plant_gb=5.0, cap_bytes=2 * GIB).memory_bytes == 2 * GIB
    request = PlantRequest(2, 1, 4 * GIB)
    assert request.ray_options() == {"num_cpus": 2, "num_gpus": 1, "memory": 4 * GIB}
    assert fits_some_node(request, [{"CPU": 8, "memory": 64 * GIB}, {"CPU": 4, "GPU": 1, "memory": 8 * GIB}])
    assert not fits_some_node(request, [{"CPU": 8, "memory": 64 * GIB}, {"CPU": 1, "GPU": 1, "memory": 64 * GIB}])


def test_scene_megapixels(tmp_path: Path):
    """Catches pixels counted from one frame only or a per-frame size ignored."""
    (tmp_path / "transforms.json").write_text(json.dumps(
        {"w": 100, "h": 50, "frames": [{"file_path": "a"}, {"file_path": "b", "w": 200, "h": 100}]}))
    assert resources.scene_megapixels(tmp_path) == pytest.approx((100 * 50 + 200 * 100) / 1e6)
    assert resources.scene_megapixels(tmp_path / "missing") is None


def test_resume_points_the_config_at_the_latest_checkpoint(tmp_path: Path):
    """Catches a resume from an older checkpoint, nerfstudio's 'N more steps' not taken off, the time budget
    restarting from zero, and a checkpoint of another method reused."""
    from tomato_nerf.batch.resume import resume_training, start_training_clock
    from tomato_nerf.workflow import method_trainer_config

    work, scene = tmp_path / "work", tmp_path / "scene"
    config = method_trainer_config("tiny-nerf", scene, work / "runs", max_iterations=100, max_seconds=60.0)
    assert resume_training(config, work, 60.0) is None  # nothing to resume
    models = work / "runs" / "scene" / "tiny-nerf" / "2026-01-01_000000" / "nerfstudio_models"
    models.mkdir(parents=True)
    start_training_clock(work, 5.0)  # 5 s trained in an earlier session
    clock = json.loads((work / "training.json").read_text())
    for step, age in ((20, 0.0), (40, 10.0)):
        (models / f"step-{step:09d}.ckpt").write_bytes(b"")
        os.utime(models / f"step-{step:09d}.ckpt", (clock["started_at"] + age, clock["started_at"] + age))
    config = method_trainer_config("tiny-nerf", scene, work / "runs", max_iterations=100, max_seconds=60.0)
    step, spent = resume_training(config, work, 60.0)
    assert step == 40 and spent == pytest.approx(15.0, abs=0.01)
    assert config.load_dir == models and config.load_step == 40 and config.get_base_dir() == models.parent
    assert config.max_num_iterations == 100 - 41 and config.max_train_seconds == pytest.approx(45.0, abs=0.01)
    other = method_trainer_config("tomato-nerf-fast", scene, work / "runs", max_iterations=100)
    assert resume_training(other, work, 60.0) is None and other.load_dir is None


def test_progress_counts_and_eta_from_this_run_only(tmp_path: Path):
    """Catches a view without the running count, skipped plants counted as this run's speed (an ETA far too
    short), and rich's 30 s speed window dropping the start (no ETA for plants slower than 30 s)."""
    from tomato_nerf.batch.manifest import PlantSpec
    from tomato_nerf.batch.runner import _Tracker
    from tomato_nerf.progress import progress_bar

    specs = [PlantSpec(f"p{i}", "scene", tmp_path) for i in range(5)]
    clock = [1000.0]
    with progress_bar(transient=False) as progress:
        progress.get_time = lambda: clock[0]
        tracker = _Tracker(tmp_path, specs, progress)
        tracker.finish({"name": "p0", "status": "done", "skipped": True}, advance=False)
        tracker.start(skipped=1)
        tracker.set_running(2)
        task = progress.tasks[0]
        assert task.description == "plants: 1 done, 2 running, 0 failed" and task.completed == 1
        clock[0] += 100.0  # this run's first plant after 100 s
        tracker.running = 1
        tracker.finish({"name": "p1", "status": "failed", "reason": "x", "skipped": False})
        assert task.description == "plants: 1 done, 1 running, 1 failed" and task.completed == 2
        assert task.time_remaining == pytest.approx(300.0, abs=1)  # 3 left at 1 per 100 s
    assert (tmp_path / "summary.csv").is_file()


def test_interrupted_plant_keeps_its_work_for_the_rerun(tmp_path: Path, monkeypatch):
    """Catches Ctrl-C deleting the plant's work folder (the rerun would start over) or recording it as failed,
    a running marker left behind, a rerun that does not get the interrupted work back, the bookkeeping files in
    the output, a failed plant's work kept (its retry must start clean), and a changed row reusing the old work."""
    from tomato_nerf.batch import plant_job
    from tomato_nerf.batch.manifest import PlantSpec
    from tomato_nerf.batch.resume import work_dir

    spec, options = PlantSpec("p", "scene", tmp_path / "scene"), plant_job.PlantOptions("tiny-nerf")
    out = tmp_path / "out"
    work, seen = work_dir(out, "p"), []

    def interrupted(spec, options, work):
        (work / "runs").mkdir()
        (work / "runs" / "state").write_text("trained so far")
        raise KeyboardInterrupt

    def finishing(spec, options, work):
        seen.append((work / "runs" / "state").is_file())
        return {"steps": 7, "resumed_from_step": 4, "psnr": 20.0, "c2c_mean_mm": None, "method": "tiny-nerf"}

    monkeypatch.setattr(plant_job, "_chain", interrupted)
    with pytest.raises(KeyboardInterrupt):
        plant_job.run_plant(spec, options, out, run_id="r1")
    assert (work / "runs" / "state").is_file() and not (out / "p").exists() and not (out / ".p.running").exists()
    monkeypatch.setattr(plant_job, "_chain", finishing)
    record = plant_job.run_plant(spec, options, out)
    assert seen == [True] and record["status"] == "done" and record["resumed_from_step"] == 4
    assert (out / "p" / "runs" / "state").is_file() and json.loads((out / "p" / "done.json").read_text())["steps"] == 7
    assert not work.exists()
    assert not [p.name for p in (out / "p").iterdir() if p.name in ("plant.json", "training.json", "trained.json")]

    other = PlantSpec("q", "scene", tmp_path / "scene")
    monkeypatch.setattr(plant_job, "_chain", interrupted)
    with pytest.raises(KeyboardInterrupt):
        plant_job.run_plant(other, options, out)
    monkeypatch.setattr(plant_job, "_chain", finishing)
    plant_job.run_plant(other, plant_job.PlantOptions("tiny-nerf", budget_s=60.0), out)  # other options: start over
    assert seen == [True, False]

    def failing(spec, options, work):
        (work / "runs").mkdir()
        raise ValueError("bad\nsecond line")

    monkeypatch.setattr(plant_job, "_chain", failing)
    record = plant_job.run_plant(PlantSpec("r", "scene", tmp_path / "scene"), options, out)
    assert record["status"] == "failed" and record["reason"] == "ValueError: bad"
    assert not work_dir(out, "r").exists() and (out / "r" / "failed.json").is_file()


def test_command_sizes_each_task_from_its_scene(tmp_path: Path, monkeypatch):
    """Catches the command submitting tasks without a memory request (or ignoring --memory-per-plant-gb), a local
    instance not sized by the plan, and the cluster path using this machine's cores instead of 1 CPU a plant."""
    pytest.importorskip("ray")
    import ray

    import tomato_nerf.batch.runner as runner
    from tomato_nerf.batch.command import Batch

    for name, (views, px) in {"small": (4, 32), "large": (40, 1000)}.items():  # 0.004 and 40 Mpx
        (tmp_path / name).mkdir()
        frames = [{"file_path": f"images/{i}.png"} for i in range(views)]
        (tmp_path / name / "transforms.json").write_text(json.dumps({"w": px, "h": px, "frames": frames}))
    (tmp_path / "plants.csv").write_text("name,scene\nsmall,small\nlarge,large\n")
    seen = {}
    monkeypatch.setattr(runner, "connect_ray", lambda options: seen.setdefault("ray_options", options) and False)
    monkeypatch.setattr(runner, "run_on_ray",
                        lambda specs, options, out, requests: seen.setdefault("requests", requests) and {})
    monkeypatch.setattr(ray, "nodes", lambda: [{"Alive": True, "Resources": {"CPU": 64, "memory": 1000 * GIB}}])
    monkeypatch.setattr(ray, "cluster_resources", lambda: {"CPU": 64, "memory": 1000 * GIB})
    monkeypatch.setattr(resources, "available_memory_bytes", lambda: 100 * GIB)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    Batch(tmp_path / "plants.csv", output_dir=tmp_path / "out", engine="ray", parallel=None).main()
    small, large = seen["requests"]["small"], seen["requests"]["large"]
    assert small.memory_bytes == 3.5 * GIB and large.memory_bytes == plant_memory_gb("tomato-nerf-fast", 40.0) * GIB
    assert large.memory_bytes > small.memory_bytes
    plan = plan_local(os.cpu_count() or 1, 100 * GIB, 0, plant_memory_gb("tomato-nerf-fast", 40.0))
    assert seen["ray_options"].num_cpus == plan.num_cpus and seen["ray_options"].memory_bytes == plan.memory_bytes
    seen.clear()
    Batch(tmp_path / "plants.csv", output_dir=tmp_path / "out", engine="ray", address="ray://head:10001",
          memory_per_plant_gb=2.0).main()
    assert seen["ray_options"].address == "ray://head:10001" and seen["ray_options"].num_cpus is None
    assert {r.ray_options()["memory"] for r in seen["requests"].values()} == {2 * GIB}
    assert {(r.cpus, r.gpus) for r in seen["requests"].values()} == {(1.0, 0.0)}
