"""Redo the evaluation and / or the point-cloud export + comparison of finished runs where they failed or timed out.

    python -m benchmarks.redo_cloud benchmarks/results/equal_budget.jsonl [--method nerfacto] [--points 10000]

nerfacto's ``ns-export pointcloud`` renders 16k-ray batches with ~400 samples per ray; on a busy 2-core CPU
that can outlast run_one's export time limit. The trained model stays in the row's ``work_dir``, so this
re-exports it (fewer points, longer limit) and writes the cloud metrics into the same row, noting
``export_points`` and ``export_redone``. The results file is rewritten atomically.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from benchmarks.results_rows import kept_config, load_rows, replace_row
from benchmarks.run_one import cloud_accuracy, time_limit
from benchmarks.scenes import get_scene


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", type=Path)
    parser.add_argument("--method", default=None, help="only rows of this method")
    parser.add_argument("--scene", default=None, help="only rows of this scene")
    parser.add_argument("--points", type=int, default=10_000)
    parser.add_argument("--timeout-s", type=float, default=1800.0)
    args = parser.parse_args()

    rows = load_rows(args.results)
    for index, row in enumerate(rows):
        wanted = (args.method in (None, row["method"])) and (args.scene in (None, row["scene"]))
        if not wanted or not ("export_error" in row or "eval_error" in row) or not row.get("work_dir"):
            continue
        scene = get_scene(row["scene"])
        config = kept_config(row)
        if config is None:
            continue
        if "eval_error" in row:
            redo_evaluation(row, config)
            replace_row(args.results, row)
        if scene.truth is None or "export_error" not in row:
            continue
        print(f"re-exporting {row['method']} on {row['scene']} ({row['budget_s']:g} s) with {args.points} points")
        start = time.perf_counter()
        row.setdefault("first_export_error", row["export_error"])
        try:
            with time_limit(args.timeout_s):
                reuse = "InputError" in row["export_error"]  # the export finished; its comparison failed
                row["cloud_metrics"] = cloud_accuracy(config, scene, Path(row["work_dir"]), args.points, row["method"], reuse)
            row.pop("export_error")
            row["export_points"] = row["cloud_metrics"].get("points_exported", args.points)
            row["export_redone"] = time.strftime("%Y-%m-%dT%H:%M:%S")
        except Exception as error:
            row["export_error"] = f"{type(error).__name__}: {error} (redo with {args.points} points)"
        row["export_seconds_redo"] = time.perf_counter() - start
        replace_row(args.results, row)
        rows[index] = row
        print(json.dumps(row.get("cloud_metrics", {}).get("pred_to_truth_mm"), indent=1) if "cloud_metrics" in row else row["export_error"])


def redo_evaluation(row: dict, config: Path) -> None:
    """ns-eval of the kept model again, into the row's image_metrics."""
    from tomato_nerf import workflow

    print(f"evaluating {row['method']} on {row['scene']} ({row['budget_s']:g} s) again")
    start = time.perf_counter()
    row.setdefault("first_eval_error", row["eval_error"])
    try:
        row["image_metrics"] = workflow.evaluate(config)
        row.pop("eval_error")
        row["eval_redone"] = time.strftime("%Y-%m-%dT%H:%M:%S")
    except Exception as error:
        row["eval_error"] = f"{type(error).__name__}: {error} (redo)"
    row["eval_seconds_redo"] = time.perf_counter() - start


if __name__ == "__main__":
    main()
