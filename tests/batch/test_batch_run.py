"""A real batch of tiny synthetic plants: one good, one broken on purpose; rerun; Ray vs sequential.

Each plant trains tiny-nerf for 5 iterations on a 16-view 32 px scene (about 40 s a plant on 2 cores).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from tomato_nerf.batch.command import Batch

pytestmark = pytest.mark.slow


def _statuses(out: Path) -> dict:
    with open(out / "summary.csv", newline="") as handle:
        return {row["name"]: row for row in csv.DictReader(handle)}


@pytest.fixture(scope="module")
def manifest(tmp_path_factory) -> Path:
    from tomato_nerf.synth import make_scene

    root = tmp_path_factory.mktemp("batch")
    make_scene(root / "good", views=16, res=32, supersample=1, gt_points=2000, seed=1)
    (root / "broken").mkdir()
    (root / "broken" / "transforms.json").write_text("{not json")
    path = root / "plants.yaml"
    path.write_text("- {name: good, scene: good, truth: good/gt_points.ply}\n- {name: broken, scene: broken}\n"
                    "- {name: again, scene: good}\n")
    return path


def _batch(manifest: Path, out: Path, engine: str) -> Batch:
    return Batch(manifest, output_dir=out, method="tiny-nerf", max_iterations=5, rays_per_batch=64, num_points=500,
                 engine=engine, parallel=2, cpus_per_plant=1)


@pytest.fixture(scope="module")
def sequential_out(manifest: Path) -> Path:
    out = manifest.parent / "out_sequential"
    _batch(manifest, out, "sequential").main()
    return out


def test_good_plant_finishes_broken_plant_recorded_with_reason(sequential_out: Path):
    """Catches one plant's failure stopping the batch, a failure without its one-line reason, a missing
    summary row or metric, a half-written (staging) folder left behind, and a second training in the same
    process failing on the first one's state (nerfstudio's global event writers pointed at a moved folder)."""
    rows = _statuses(sequential_out)
    assert list(rows) == ["good", "broken", "again"]
    assert rows["good"]["status"] == "done" and rows["good"]["steps"] == "5"
    assert rows["again"]["status"] == "done" and rows["again"]["c2c_mean_mm"] == "", rows["again"]["reason"]
    assert float(rows["good"]["psnr"]) > 5 and float(rows["good"]["c2c_mean_mm"]) > 0
    assert rows["broken"]["status"] == "failed" and "transforms.json: is not valid JSON" in rows["broken"]["reason"]
    assert "\n" not in rows["broken"]["reason"]
    assert (sequential_out / "good" / "done.json").is_file() and (sequential_out / "good" / "export" / "point_cloud.ply").is_file()
    assert not (sequential_out / "broken" / "done.json").exists()
    assert not [p.name for p in sequential_out.iterdir() if ".partial-" in p.name]
    assert "| good | done |" in (sequential_out / "summary.md").read_text()
    # traits of every finished plant: its height and fruit, or the one line saying why the cloud gave none
    record = json.loads((sequential_out / "good" / "done.json").read_text())
    assert ("fruit_count" in record and float(rows["good"]["height"]) > 0) or "fruit-coloured" in record["traits_note"]
    # the moved run's config.yml names its final folder, so ns-viewer / ns-export --load-config work on it
    (config_path,) = (sequential_out / "good").rglob("config.yml")
    import yaml

    config = yaml.load(config_path.read_text(), Loader=yaml.Loader)
    assert ".partial-" not in config_path.read_text()
    assert config.get_base_dir() == config_path.parent and config.get_base_dir().is_relative_to(sequential_out / "good")


def test_rerun_skips_finished_plant_and_retries_failed(manifest: Path, sequential_out: Path):
    """Catches a rerun that trains a finished plant again (its done.json would be rewritten) or that
    treats a failed plant as finished."""
    done = sequential_out / "good" / "done.json"
    before = (done.stat().st_mtime_ns, done.read_text())
    records = _batch(manifest, sequential_out, "sequential").main()
    assert records["good"]["skipped"] is True and records["again"]["skipped"] is True
    assert records["broken"]["skipped"] is False
    assert (done.stat().st_mtime_ns, done.read_text()) == before
    assert _statuses(sequential_out)["good"]["status"] == "done"
    assert json.loads((sequential_out / "broken" / "failed.json").read_text())["status"] == "failed"


def test_ray_path_gives_the_sequential_statuses(manifest: Path, sequential_out: Path):
    """Catches the Ray path diverging from the sequential one (a task that runs other code, loses its
    record, or turns a plant failure into a lost task): local Ray, num_cpus=2, same summary statuses/steps."""
    pytest.importorskip("ray")
    out = manifest.parent / "out_ray"
    _batch(manifest, out, "ray").main()
    ray_rows, seq_rows = _statuses(out), _statuses(sequential_out)
    for name in ("good", "broken", "again"):
        assert (ray_rows[name]["status"], ray_rows[name]["steps"], ray_rows[name]["reason"]) == (
            seq_rows[name]["status"], seq_rows[name]["steps"], seq_rows[name]["reason"])


def test_without_ray_runs_one_after_another_and_says_so(tmp_path: Path, monkeypatch, capsys):
    """Catches `batch` needing Ray (an ImportError when the extra is not installed) or switching to the
    sequential path silently; one broken plant keeps it quick."""
    import tomato_nerf.batch.runner as runner

    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "transforms.json").write_text("[]")
    manifest = tmp_path / "plants.csv"
    manifest.write_text("name,scene\nbroken,broken\n")
    monkeypatch.setattr(runner, "ray_available", lambda: False)
    monkeypatch.setattr(runner, "run_on_ray", lambda *args, **kwargs: pytest.fail("Ray used without Ray"))
    records = _batch(manifest, tmp_path / "out", "auto").main()
    assert records["broken"]["status"] == "failed" and records["broken"]["reason"]
    assert "Ray is not installed" in capsys.readouterr().out
