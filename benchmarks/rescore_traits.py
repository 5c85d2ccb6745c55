"""Measure the traits of kept runs again: re-export each cloud with today's exporter and score today's traits code.

    python -m benchmarks.rescore_traits benchmarks/results/traits.jsonl [--scene S] [--no-reexport]

The traits block's runs keep their models (``python -m benchmarks --blocks traits --keep-work``). When the export
or the traits code changes, this redoes what follows training, for every row whose ``work_dir`` still holds the
model: ``ns-export pointcloud`` (same number of points, unless ``--no-reexport``), the comparison with the true
surface and ``tomato-nerf traits`` against ``traits_truth.json``. The row keeps its training numbers; its cloud and
traits numbers are replaced, the first ones kept under ``first_cloud_metrics`` / ``first_traits``, and
``rescored`` records when and at which commit. The results file is rewritten atomically, one row at a time.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from benchmarks.capture_greenhouse import git_commit
from benchmarks.results_rows import kept_config, load_rows, replace_row
from benchmarks.run_one import cloud_accuracy, traits_row
from benchmarks.scenes import get_scene

REPO = Path(__file__).resolve().parents[1]


def rescore(row: dict, reexport: bool, points: int) -> dict:
    """``row`` with its cloud (when ``reexport``) and traits measured again from its kept model."""
    scene = get_scene(row["scene"])
    work = Path(row["work_dir"])
    config = kept_config(row)
    if config is None or scene.traits_truth is None:
        raise FileNotFoundError(f"{row['scene']}: no kept model in {work} or no traits truth")
    start = time.perf_counter()
    if reexport:
        row.setdefault("first_cloud_metrics", row.get("cloud_metrics"))
        row["cloud_metrics"] = cloud_accuracy(config, scene, work, points, row["method"])
        row["export_seconds_rescore"] = time.perf_counter() - start
    row.setdefault("first_traits", row.get("traits"))
    row["traits"] = traits_row(work / "export" / "point_cloud.ply", scene, work, config.parent)
    row["rescored"] = {"time": time.strftime("%Y-%m-%dT%H:%M:%S"), "commit": git_commit(), "reexported": reexport,
                       "load_average_at_start": os.getloadavg()[0]}
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", type=Path)
    parser.add_argument("--scene", default=None, help="only rows of this scene")
    parser.add_argument("--no-reexport", action="store_true", help="score the cloud already exported")
    parser.add_argument("--points", type=int, default=100_000)
    args = parser.parse_args()
    for row in load_rows(args.results):
        if args.scene not in (None, row["scene"]) or not row.get("work_dir") or not Path(row["work_dir"]).is_dir():
            continue
        print(f"rescoring {row['method']} on {row['scene']} ({row['budget_s']:g} s)")
        row = rescore(row, not args.no_reexport, args.points)
        replace_row(args.results, row)
        print({k: v for k, v in (row["traits"].get("against_truth") or row["traits"]).items()})


if __name__ == "__main__":
    main()
