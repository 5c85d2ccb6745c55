"""The benchmark suite's bookkeeping: a diverged run is written and shown, never dropped; the Pareto front."""

from __future__ import annotations

import copy
import json
import sys

import pytest
from hypothesis import given
from hypothesis import strategies as st

from benchmarks import figures, readme_section, report, rows, run_one, tables
from benchmarks.scenes import Scene
from benchmarks.suite import row_key


def test_a_run_that_diverges_is_written_with_its_reason(tmp_path, monkeypatch):
    from tomato_nerf.trainer import TrainingDiverged

    def diverge(config, curve):
        curve.append({"t": 0.5, "step": 3, "train_psnr": None, "loss": float("nan")})
        raise TrainingDiverged("step 3: loss term rgb_loss is nan")

    monkeypatch.setattr(run_one, "get_scene", lambda name: Scene(name, tmp_path / "scene", None))
    monkeypatch.setattr(run_one, "train_with_curve", diverge)
    output = tmp_path / "results.jsonl"
    monkeypatch.setattr(sys, "argv", ["run_one", "--method", "tomato-nerf-fast", "--scene", "s", "--budget-s", "5",
                                      "--output", str(output), "--work-dir", str(tmp_path / "work"), "--overrides", "num_levels", "4"])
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
    latest = rows.latest_per_key([first, other, second])
    assert {row_key(r) for r in latest} == {row_key(first), row_key(other)}
    assert [r["image_metrics"]["psnr"] for r in latest if not r["overrides"]] == [14.0]


def test_overrides_are_typed_values_or_bare_words():
    """tyro parses ``--overrides NAME VALUE ...`` as bool, int, float, then string: a bug in that order would turn
    ``False`` into a string (truthy) or ``16`` into a float; a dangling name is an error, not a silent no-op."""
    import tyro

    from benchmarks.run_one import RunOneCommand

    base = ["--method", "tiny-nerf", "--scene", "lego-100", "--budget-s", "5", "--output", "x.jsonl"]
    args = tyro.cli(RunOneCommand, args=base + ["--overrides", "num_layers", "16", "datamanager.multiscale", "False",
                                                "silhouette_loss_mult", "0.0", "proposal", "fast"])
    assert args.overrides == {"num_layers": 16, "datamanager.multiscale": False, "silhouette_loss_mult": 0.0, "proposal": "fast"}
    assert [type(v) for v in args.overrides.values()] == [int, bool, float, str]
    with pytest.raises(SystemExit):
        tyro.cli(RunOneCommand, args=base + ["--overrides", "num_layers"])


@given(st.lists(st.tuples(st.floats(0.1, 100.0), st.floats(-50.0, 50.0)), min_size=1, max_size=30), st.booleans())
def test_pareto_front_holds_exactly_the_points_nobody_beats(points, higher_is_better):
    def beats(a, b) -> bool:  # a at most as slow and strictly better, or faster and at least as good
        better = a[1] > b[1] if higher_is_better else a[1] < b[1]
        as_good = a[1] >= b[1] if higher_is_better else a[1] <= b[1]
        return (a[0] <= b[0] and better) or (a[0] < b[0] and as_good)

    front = figures.pareto_front(points, higher_is_better)
    unbeaten = {p for p in points if not any(beats(q, p) for q in points)}
    assert set(front) <= set(points)
    assert set(front) == unbeaten


def test_a_coverage_cell_not_run_at_its_budget_points_to_the_longer_runs_of_that_pair():
    coverage = [_row("tomato-nerf-fast", 21.5), _row("tomato-nerf", 20.0, scene="lego-100"), _row("nerfacto", 11.9, scene="lego-100")]
    longer = [_row("nerfacto", 17.6, budget_s=600.0), _row("nerfacto", 18.8, budget_s=1800.0)]
    lines = tables.coverage_matrix(coverage, longer).splitlines()
    assert lines[0] == "| scene | tomato-nerf-fast | tomato-nerf | nerfacto |"
    assert lines[2] == "| lego-100 | not run | 20.00 (10) | 11.90 (10) |"
    assert lines[3] == "| synth-tomato-64 | 21.50 (10) | not run | see 10, 30 min above |"


def test_a_single_scale_run_scored_again_at_every_scale_fills_the_scale_table_and_the_readme_clause():
    per_scale = {"psnr_1x": 26.5, "psnr_2x": 28.7, "psnr_4x": 30.4, "psnr_8x": 27.9, "psnr": 28.4, "ssim": 0.9}
    on = _row("tomato-nerf-fast", None, tag="ablation/full-rerun", multiscale=True, budget_s=300.0, image_metrics=per_scale,
              time="2026-12-14T00:41:47")
    off = _row("tomato-nerf-fast", 29.3, tag="ablation/multiscale-off-rerun", multiscale=False, budget_s=300.0,
               overrides={"datamanager.multiscale": False}, time="2026-12-14T00:41:48")
    assert rows.metric(off, "psnr") == 29.3 and rows.metric(off, "psnr", "4x") is None
    assert rows.metric(off, "psnr", None) is None  # a 1x-only run has no scale mean to show
    assert tables.scales_section([on, off], "ablation.jsonl") == [] and readme_section.multiscale_clause([on, off]) == ""

    off["image_metrics_all_scales"] = {"psnr_1x": 29.3, "psnr_2x": 28.7, "psnr_4x": 23.5, "psnr_8x": 20.8, "psnr": 25.5, "ssim": 0.85}
    assert rows.metric(off, "psnr") == 29.3 and rows.metric(off, "psnr", "8x") == 20.8 and rows.metric(off, "psnr", None) == 25.5
    section = "\n".join(tables.scales_section([on, off], "ablation.jsonl"))
    assert "| multiscale-off-rerun | 1 only | 10 | 29.30 | 28.70 | 23.50 | 20.80 | 25.50 | 0.850 | - |" in section
    assert "| full-rerun | 1, 1/2, 1/4, 1/8 | 10 | 26.50 | 28.70 | 30.40 | 27.90 | 28.40 | 0.900 | - |" in section
    clause = readme_section.multiscale_clause([on, off])
    assert "better at full resolution after 5 min side by side on synth-tomato-64 (29.3 vs 26.5 dB at 1x)" in clause
    assert "1/4: 23.5 vs 30.4 dB; 1/8: 20.8 vs 27.9 dB" in clause
    assert readme_section.multiscale_clause([on, dict(off, time="2026-12-14T02:00:00")]) == ""  # not side by side: no like-for-like claim


def test_rescoring_writes_a_config_with_multiscale_evaluation_beside_the_run(tmp_path):
    import yaml

    from benchmarks.rescore_scales import config_scored_at_every_scale
    from tomato_nerf.method_configs import tomato_nerf_fast_method

    config = copy.deepcopy(tomato_nerf_fast_method.config)
    config.pipeline.datamanager.multiscale = False
    run = tmp_path / "runs" / "scene" / "tomato-nerf-fast" / "stamp"
    run.mkdir(parents=True)
    (run / "config.yml").write_text(yaml.dump(config))
    path = config_scored_at_every_scale(run / "config.yml")
    loaded = yaml.load(path.read_text(), Loader=yaml.Loader)
    assert path.parent == run and path.name != "config.yml"
    assert loaded.pipeline.datamanager.multiscale is True and loaded.pipeline.datamanager.active_scales() == (1, 2, 4, 8)
    assert yaml.load((run / "config.yml").read_text(), Loader=yaml.Loader).pipeline.datamanager.multiscale is False


def test_replacing_a_row_keeps_the_other_rows_and_their_order(tmp_path):
    from benchmarks.results_rows import replace_row

    rows = [_row("tiny-nerf", 12.0, time="t0"), _row("tiny-nerf", 13.0, time="t1"), _row("nerfacto", 11.0, time="t1"),
            _row("tiny-nerf", 14.0, time="t1", overrides={"num_layers": 16}, tag="citrus/layers-16")]  # its pair: same second
    path = tmp_path / "runs.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    changed = dict(rows[1], cloud_metrics={"pred_to_truth_mm": {"mean": 7.0}})
    replace_row(path, changed)
    assert [json.loads(line) for line in path.read_text().splitlines()] == [rows[0], changed, rows[2], rows[3]]
    assert [p.name for p in tmp_path.iterdir()] == ["runs.jsonl"]  # no temporary file left behind


def test_the_preset_advice_quotes_a_quieter_run_of_the_same_preset_and_budget_only():
    busy = _row("tomato-nerf-fast", 26.4, budget_s=600.0, load_average_at_start=6.5, iterations=336)
    quiet = _row("tomato-nerf-fast", 28.2, budget_s=600.0, load_average_at_start=4.4, iterations=1125)
    assert readme_section.quieter_run(busy, [quiet]).endswith("the same 10 minutes bought 1125 iterations: 28.2 dB")
    assert readme_section.quieter_run(busy, [quiet], ["nerfacto"]).startswith(" with nerfacto beside it (load average 6.5);")
    assert readme_section.quieter_run(busy, [quiet]).startswith(" (load average 6.5);")  # no partner named when none ran beside it
    three_at_once = dict(quiet, load_average_at_start=0.8, iterations=877)  # lower load at its start, partners started with it
    assert readme_section.quieter_run(busy, [three_at_once, quiet]).endswith("bought 1125 iterations: 28.2 dB")
    variant = dict(quiet, overrides={"datamanager.multiscale": False})
    shorter = dict(quiet, budget_s=300.0)
    busier = dict(quiet, load_average_at_start=9.0)
    assert readme_section.quieter_run(busy, [variant, shorter, busier]) == ""


def test_the_scale_loss_weight_clause_compares_runs_started_beside_a_preset_run_only():
    def scored(psnrs, **extra):
        metrics = {f"psnr_{s}": v for s, v in zip(rows.SCALES, psnrs)}
        return _row("tomato-nerf-fast", None, budget_s=600.0, multiscale=True, image_metrics=metrics, iterations=877, **extra)

    preset = scored([27.9, 30.3, 31.1, 28.5], time="2026-12-14T05:09:20")
    p1 = scored([29.6, 31.8, 29.6, 25.9], time="2026-12-14T05:09:21", overrides={"datamanager.scale_loss_exponent": 1.0})
    late = scored([1.0, 1.0, 1.0, 1.0], time="2026-12-14T07:00:00", overrides={"datamanager.scale_loss_exponent": 0.0})
    clause = readme_section.exponent_clause([late, preset, p1])
    assert "p = 2: 27.9 / 30.3 / 31.1 / 28.5 dB" in clause and "p = 1: 29.6 / 31.8 / 29.6 / 25.9 dB" in clause
    assert "p = 0" not in clause  # not run beside the preset
    assert readme_section.exponent_clause([p1]) == ""


def test_runs_started_within_a_minute_are_grouped_as_side_by_side():
    rows = [_row("tomato-nerf-fast", 28.0, tag="multiscale/on", time="2026-12-14T04:40:10", load_average_at_start=4.4),
            _row("tomato-nerf-fast", 30.0, tag="multiscale/loss-p0", time="2026-12-14T05:09:20", load_average_at_start=0.8),
            _row("tomato-nerf-fast", 31.0, tag="multiscale/off", time="2026-12-14T04:40:11", load_average_at_start=4.5),
            _row("tomato-nerf-fast", 28.0, tag="multiscale/on-p2", time="2026-12-14T05:09:50", load_average_at_start=0.8)]
    assert tables.ran_together(rows) == ("Ran side by side, so like for like within a group: on, off (load average 4.4 at "
                                         "the start); loss-p0, on-p2 (load average 0.8 at the start).")
