"""Summary of a GPU check (``benchmarks/gpu_check.sh``): per scene, each method's steps per second and its ratio to
nerfacto's in the same run, and the seconds until its training-batch PSNR first reached 30 and 33 dB.

    .venv/bin/python -m benchmarks.gpu_summary .cache/gpu_check/gpu_check.jsonl --output .cache/gpu_check/gpu_summary.json

The training batch's PSNR is what the curve holds (``train_curve``: seconds, step, train PSNR every few seconds): a
time-to-quality on training rays, not on held-out views (the rows' ``metrics`` give those at the end).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional

import tyro

from benchmarks.results_rows import load_rows

THRESHOLDS_DB = (30.0, 33.0)


def first_time_at(curve: List[dict], threshold: float) -> Optional[float]:
    """Seconds at which the curve's train PSNR first reached ``threshold`` (None: never)."""
    for point in curve:
        if point.get("train_psnr") is not None and point["train_psnr"] >= threshold:
            return float(point["t"])
    return None


def steps_per_second(row: dict) -> Optional[float]:
    curve = row.get("train_curve") or []
    if len(curve) < 2 or curve[-1]["t"] <= curve[0]["t"]:
        return None
    return (curve[-1]["step"] - curve[0]["step"]) / (curve[-1]["t"] - curve[0]["t"])


def summarise(rows: List[dict]) -> Dict[str, Dict[str, dict]]:
    """{scene: {method: {steps_per_s, vs_nerfacto, seconds_to_30_db, seconds_to_33_db, device}}}."""
    table: Dict[str, Dict[str, dict]] = {}
    for row in rows:
        entry = {"steps_per_s": steps_per_second(row), "device": (row.get("machine") or {}).get("gpu"),
                 **{f"seconds_to_{t:g}_db": first_time_at(row.get("train_curve") or [], t) for t in THRESHOLDS_DB}}
        table.setdefault(row["scene"], {})[row["method"]] = entry
    for methods in table.values():
        base = (methods.get("nerfacto") or {}).get("steps_per_s")
        for entry in methods.values():
            entry["vs_nerfacto"] = None if not base or entry["steps_per_s"] is None else entry["steps_per_s"] / base
    return table


@dataclass
class GpuSummary:
    rows: tyro.conf.Positional[Path]
    output: Optional[Path] = None


def main(args: GpuSummary) -> None:
    table = summarise(load_rows(args.rows))
    for scene, methods in table.items():
        for method, entry in methods.items():
            ratio = "" if entry["vs_nerfacto"] is None else f", x{entry['vs_nerfacto']:.2f} nerfacto's"
            speed = "too few steps for a rate" if entry["steps_per_s"] is None else f"{entry['steps_per_s']:.1f} steps/s"
            print(f"{scene} {method}: {speed}{ratio}; train PSNR 30 dB at "
                  f"{entry['seconds_to_30_db']} s, 33 dB at {entry['seconds_to_33_db']} s")
    if args.output:
        args.output.write_text(json.dumps(table, indent=1))


if __name__ == "__main__":
    main(tyro.cli(GpuSummary))
