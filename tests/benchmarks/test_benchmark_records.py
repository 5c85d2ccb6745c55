"""The benchmark suite's bookkeeping: a diverged run is written and shown, never dropped; the Pareto front."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from benchmarks import report, run_one
from benchmarks.scenes import Scene
from benchmarks.suite import parse_overrides, row_key


def test_a_run_that_diverges_is_written_with_its_reason(tmp_path, monkeypatch):
    from tomato_nerf.trainer import TrainingDiverged

    def diverge(config, curve):
        curve.append({"t": 0.5, "step": 3, "train_psnr": None, "loss": float("nan")})
        raise TrainingDiverged("step 3: loss term rgb_loss is nan")

    monkeypatch.setattr(run_one, "get_scene", lambda name: Scene(name, tmp_path / "scene", None))
    monkeypatch.setattr(run_one, "train_with_curve", diverge)
    output = tmp_path / "results.jsonl"
    monkeypatch.setattr(sys, "argv", ["run_one", "--method", "tomato-nerf-fast", "--scene", "s", "--budget-s", "5",
                                      "--output", str(output), "--work-dir", str(tmp_path / "work"), "--set", "num_levels=4"])
    run_one.main()
    (row,) = [json.loads(line) for line in output.read_text().splitlines()]
    assert row["diverged"] is True and "rgb_loss is nan" in row["error"]
    assert row["overrides"] == {"num_levels": 4} and row["train_curve"][0]["step"] == 3
    assert "image_metrics" not in row  # nothing evaluated from a model that did not finish


def _row(method: str, psnr, **extra) -> dict:
    row = {"method": method, "scene": "synth-tomato-64", "budget_s": 60.0, "overrides": {}, "tag": "", "iterations": 10,
           "train_seconds": 60.0, "rays_per_s": 100.0, "rays_per_batch": 1024, "diverged": False}
    if psnr is not None:
        row["image_metrics"] = {"psnr": psnr, "ssim": 0.5, "lpips": 0.3}
    row.update(extra)
    return row


def test_the_report_lists_a_diverged_run_beside_the_good_ones(tmp_path):
    results, docs = tmp_path / "results", tmp_path / "docs"
    results.mkdir()
    rows = [_row("tomato-nerf-fast", 21.5), _row("tomato-nerf", None, diverged=True, error="step 3: nan")]
    (results / "coverage.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    readme = tmp_path / "README.md"
    readme.write_text(f"# title\n{report.START}\nold\n{report.END}\nrest\n")
    report.build(results, docs, readme)
    coverage = (docs / "benchmarks.md").read_text().split("## Coverage", 1)[1].split("\n## ", 1)[0]
    lines = [line for line in coverage.splitlines() if line.startswith("| synth-tomato-64")]
    assert len(lines) == 2
    assert any("tomato-nerf |" in line and "DIVERGED" in line for line in lines)
    assert any("tomato-nerf-fast" in line and "21.50" in line and "| ok" in line for line in lines)
    text = readme.read_text()
    assert text.startswith("# title\n") and text.endswith("\nrest\n") and "old" not in text
    (matrix_line,) = [line for line in text.splitlines() if line.startswith("| synth-tomato-64")]
    assert matrix_line == "| synth-tomato-64 | 21.50 (10) | DIVERGED |"  # columns: tomato-nerf-fast, tomato-nerf
    assert "synth-tomato-64: `tomato-nerf-fast` (21.5 dB)" in text


def test_a_rerun_replaces_the_earlier_row_of_the_same_run():
    first, second = _row("tiny-nerf", 12.0, diverged=True), _row("tiny-nerf", 14.0)
    other = _row("tiny-nerf", 13.0, overrides={"num_layers": 16})
    latest = report.latest_per_key([first, other, second])
    assert {row_key(r) for r in latest} == {row_key(first), row_key(other)}
    assert [r["image_metrics"]["psnr"] for r in latest if not r["overrides"]] == [14.0]


def test_overrides_are_python_literals_or_bare_words():
    assert parse_overrides(["num_layers=16", "datamanager.multiscale=False", "proposal=fast"]) == {
        "num_layers": 16, "datamanager.multiscale": False, "proposal": "fast"}
    with pytest.raises(SystemExit, match="expected key=value"):
        parse_overrides(["num_layers"])


@given(st.lists(st.tuples(st.floats(0.1, 100.0), st.floats(-50.0, 50.0)), min_size=1, max_size=30), st.booleans())
def test_pareto_front_holds_exactly_the_points_nobody_beats(points, higher_is_better):
    def beats(a, b) -> bool:  # a at most as slow and strictly better, or faster and at least as good
        better = a[1] > b[1] if higher_is_better else a[1] < b[1]
        as_good = a[1] >= b[1] if higher_is_better else a[1] <= b[1]
        return (a[0] <= b[0] and better) or (a[0] < b[0] and as_good)

    front = report.pareto_front(points, higher_is_better)
    unbeaten = {p for p in points if not any(beats(q, p) for q in points)}
    assert set(front) <= set(points)
    assert set(front) == unbeaten
