"""The `compare` command end to end: files written (atomically), JSON consistent, bad input -> exit 2."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.geometry.conftest import write_ply
from tomato_nerf.geometry import outputs as report
from tomato_nerf.geometry.command import run
from tomato_nerf.geometry.compare import CompareOptions
from tomato_nerf.geometry.compare_files import compare_files
from tomato_nerf.geometry.outputs import REPORT_FILES

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture()
def cloud_files(tmp_path, tomato_cloud):
    rng = np.random.default_rng(2)
    pred = tomato_cloud[::2] + rng.normal(scale=0.003, size=tomato_cloud[::2].shape) + [0.01, 0.0, 0.0]
    write_ply(tmp_path / "pred.ply", pred)
    write_ply(tmp_path / "ref.ply", tomato_cloud)
    return tmp_path / "pred.ply", tmp_path / "ref.ply"


@pytest.mark.slow
def test_cli_subprocess_writes_all_files(tmp_path, cloud_files):
    pred, ref = cloud_files
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "tomato_nerf.geometry.command", str(pred), str(ref),
         "--align", "icp", "--units", "m", "--output-dir", str(out)],
        cwd=REPO, capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "pred → ref" in proc.stdout
    assert sorted(p.name for p in out.iterdir()) == sorted(REPORT_FILES)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["distance_unit"] == "mm" and metrics["alignment"]["method"] == "icp"
    # ICP removes the 10 mm shift: what is left is the noise (3D std 3 mm -> NN distance of a few mm).
    assert 0.5 < metrics["pred_to_ref"]["mean"] < 5.0
    assert metrics["chamfer"] == pytest.approx(0.5 * (metrics["pred_to_ref"]["mean"] + metrics["ref_to_pred"]["mean"]))
    assert "| mean |" in (out / "metrics.md").read_text()
    for name in ("error_views.png", "error_histogram.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob(".out.partial-*"))


@pytest.mark.slow
def test_cli_subprocess_bad_input_is_one_line_exit_2(tmp_path, cloud_files):
    _, ref = cloud_files
    proc = subprocess.run(
        [sys.executable, "-m", "tomato_nerf.geometry.command", str(tmp_path / "missing.ply"), str(ref),
         "--output-dir", str(tmp_path / "out")],
        cwd=REPO, capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "does not exist" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()


def test_in_process_run_updates_an_existing_folder(tmp_path, cloud_files, capsys):
    pred, ref = cloud_files
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    (out / "metrics.json").write_text("old")
    run([str(pred), str(ref), "--output-dir", str(out), "--normalized", "--sor-neighbors", "20"])
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["mode"] == "normalized" and metrics["options"]["sor_neighbors"] == 20
    assert (out / "keep.txt").read_text() == "mine"
    assert all((out / name).exists() for name in REPORT_FILES)
    assert "normalized" in capsys.readouterr().out


def test_in_process_run_exits_2_on_input_error(tmp_path, cloud_files, capsys):
    pred, _ = cloud_files
    bad = tmp_path / "cloud.txt"
    bad.write_text("1 2 3\n")
    with pytest.raises(SystemExit) as exit_info:
        run([str(pred), str(bad), "--output-dir", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    assert "unsupported" in capsys.readouterr().err


def test_interrupted_write_leaves_nothing(tmp_path, cloud_files, monkeypatch):
    pred, ref = cloud_files

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(report, "plot_error_histogram", broken)
    with pytest.raises(RuntimeError):
        compare_files(pred, ref, tmp_path / "out", CompareOptions(sor_neighbors=0))
    assert not (tmp_path / "out").exists()
    assert not list(tmp_path.glob(".out.partial-*"))
    # An existing folder keeps its old files, gets none of the new ones and no staged leftovers.
    out = tmp_path / "out"
    out.mkdir()
    (out / "metrics.json").write_text("old")
    with pytest.raises(RuntimeError):
        compare_files(pred, ref, out, CompareOptions(sor_neighbors=0))
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json"]
    assert (out / "metrics.json").read_text() == "old"


def test_output_path_that_is_a_file(tmp_path, cloud_files):
    from tomato_nerf.errors import InputError

    pred, ref = cloud_files
    (tmp_path / "out").write_text("x")
    with pytest.raises(InputError, match="not a folder"):
        compare_files(pred, ref, tmp_path / "out", CompareOptions(sor_neighbors=0))


def test_compare_is_a_subcommand_of_tomato_nerf():
    """Fails (not skips) when `tomato_nerf.cli` or any subcommand it registers cannot be imported: that is a
    broken `tomato-nerf` command for every user, not a missing optional piece."""
    import tyro

    from tomato_nerf.cli import _commands
    from tomato_nerf.geometry.command import Compare

    commands = _commands()

    parsed = tyro.cli(commands, args=["compare", "p.ply", "r.ply", "--output-dir", "o", "--align", "icp-scale"])
    assert isinstance(parsed, Compare)
    assert (parsed.pred, parsed.ref, parsed.align) == (Path("p.ply"), Path("r.ply"), "icp-scale")
