"""Reading benchmark rows and the values a table or sentence quotes from one row (metrics, status, formatting)."""

from __future__ import annotations

import math
from datetime import datetime
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

from benchmarks.results_rows import load_rows
from benchmarks.suite import row_key

# the command that wrote each results file's rows (quoted above its table)
COMMANDS = {
    "step_speed.jsonl": "python -m benchmarks.step_speed --scene synth-tomato-128 --rays 4096 --steps 5  (or: python -m benchmarks --blocks step)",
    "equal_budget.jsonl": "python -m benchmarks --blocks equal-10min --parallel 2",
    "ablation.jsonl": "python -m benchmarks --blocks ablation --parallel 2",
    "long.jsonl": "python -m benchmarks --blocks long --parallel 2` runs the two pairs one after the other; this session ran them at the same time: "
    "`python -m benchmarks --methods nerfacto tomato-nerf --scenes synth-tomato-128 --budgets 1800 --output benchmarks/results/long.jsonl --parallel 2` "
    "and the same with `--scenes fern`, side by side",
    "coverage.jsonl": "python -m benchmarks --blocks coverage --parallel 2 --coverage-budget {budget}",
    "citrus.jsonl": "python -m benchmarks --blocks citrus --parallel 2 --citrus-budget {budget}",
    "quick.jsonl": "python -m benchmarks --quick",
    "background.jsonl": "python -m benchmarks --blocks background",
    "traits.jsonl": "python -m benchmarks --blocks traits",
    "chain.jsonl": "python -m benchmarks --blocks chain",
    "chain_traits.jsonl": "python -m benchmarks --blocks chain-traits",
    "multiscale.jsonl": "python -m benchmarks --blocks multiscale --parallel 2 --keep-work` (the three s^p runs: that command twice "
    "at once, with `--skip-tags multiscale/on-p2` and with `--skip-tags multiscale/loss-p0 multiscale/loss-p1`), then "
    "`python -m benchmarks.rescore_scales benchmarks/results/multiscale.jsonl",
}


def read_rows(path: Path) -> List[dict]:
    """The file's rows, each tagged with the file's name (``_file``)."""
    return [dict(row, _file=path.name) for row in load_rows(path)]


def latest_per_key(rows: Iterable[dict]) -> List[dict]:
    """The last row of each run key: a rerun (e.g. a retried failure) replaces the earlier one."""
    by_key: Dict[str, dict] = {}
    for row in rows:
        by_key[row_key(row)] = row
    return list(by_key.values())


SCALES = ("1x", "2x", "4x", "8x")


def all_scales(row: dict) -> Optional[dict]:
    """Per-scale image metrics: a multiscale run's own, or a single-scale run's from benchmarks.rescore_scales."""
    if row.get("multiscale"):
        return row.get("image_metrics")
    return row.get("image_metrics_all_scales")


def metric(row: dict, name: str, scale: Optional[str] = "1x") -> Optional[float]:
    """An image metric at one scale (``name_1x``; single-scale runs store the plain name), or the scale mean
    (``scale=None``; for a single-scale run only when it was scored again at every scale)."""
    if scale == "1x" and not row.get("multiscale"):
        return (row.get("image_metrics") or {}).get(name)
    values = all_scales(row) or {}
    return values.get(name if scale is None else f"{name}_{scale}")


def cloud(row: dict, name: str) -> Optional[float]:
    values = (row.get("cloud_metrics") or {}).get("pred_to_truth_mm") or {}
    return values.get(name)


def no_plant_points(row: dict) -> bool:
    """The exported cloud has no point inside the plant box (+10 %): nothing to measure, the model missed the plant."""
    return (row.get("cloud_metrics") or {}).get("points_in_crop") == 0


def cloud_cell(row: dict, name: str) -> str:
    return "no points on plant" if no_plant_points(row) else fmt(cloud(row, name))


def fscore(row: dict) -> Tuple[Optional[float], Optional[float]]:
    """(F-score, its threshold in mm) at the first threshold compare reports."""
    scores = (row.get("cloud_metrics") or {}).get("fscore") or []
    if not scores:
        return None, None
    return scores[0].get("fscore"), scores[0].get("threshold")


def status(row: dict) -> str:
    if row.get("failed"):
        return "FAILED"
    if row.get("diverged"):
        return "DIVERGED"
    notes = []
    if row.get("eval_error"):
        notes.append("eval failed")
    if row.get("export_error"):
        notes.append("no cloud: " + ("export timed out" if "Timeout" in row["export_error"] else "export failed"))
    if row.get("export_redone"):
        notes.append(f"cloud measured again by redo_cloud, {row.get('export_points')} points")
    return "ok" + (f" ({'; '.join(notes)})" if notes else "")


def fmt(value, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, int):
        return str(value)
    return f"{value:.{digits}f}"


def describe(row: dict) -> str:
    overrides = row.get("overrides") or {}
    return ", ".join(f"{k}={v}" for k, v in overrides.items()) or "preset"


def started_together(a: dict, b: dict, seconds: float = 60.0) -> bool:
    """Two runs of one side-by-side pair: started within ``seconds`` of each other."""
    return abs((datetime.fromisoformat(a["time"]) - datetime.fromisoformat(b["time"])).total_seconds()) <= seconds


def side_by_side(a: dict, b: dict) -> bool:
    """Two runs of one comparison: same method, scene and budget, started together (their flags may differ)."""
    return same_setting(a, b) and started_together(a, b)


def same_setting(a: dict, b: dict) -> bool:
    return (a["method"], a["scene"], a["budget_s"]) == (b["method"], b["scene"], b["budget_s"])


def short_tag(row: dict) -> str:
    """'off' for tag 'multiscale/off'; the method for an untagged run."""
    return row.get("tag", "").split("/", 1)[-1] or row["method"]


def budget_of(rows: Sequence[dict]) -> str:
    budgets = sorted({r["budget_s"] for r in rows})
    return "/".join(f"{b:g}" for b in budgets) if budgets else "?"


NUMBER_WORDS = ("no", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine")


def count_word(n: int) -> str:
    """'four' for 4 (a count in a sentence); digits from 10 on."""
    return NUMBER_WORDS[n] if 0 <= n < len(NUMBER_WORDS) else str(n)


def cores_of(rows: Sequence[dict]) -> str:
    """The CPU cores of the machine the rows were measured on ('2'; '2/4' when they differ)."""
    cores = sorted({(r.get("machine") or {}).get("cores") for r in rows} - {None})
    return "/".join(str(c) for c in cores) or "?"


def load_span(rows: Sequence[dict]) -> str:
    """'6.5-9.3': the range of the load average at the start of the rows' runs."""
    loads = [r["load_average_at_start"] for r in rows if r.get("load_average_at_start") is not None]
    return f"{min(loads):.1f}-{max(loads):.1f}" if loads else "?"
