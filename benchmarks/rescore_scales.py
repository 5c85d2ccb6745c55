"""Score single-scale runs again at every scale of multiscale training (1x, 1/2, 1/4, 1/8).

    python -m benchmarks.rescore_scales benchmarks/results/ablation.jsonl --tag ablation/multiscale-off-rerun

A run trained with ``datamanager.multiscale=False`` is evaluated at full resolution only, so the ablation could
not say what multiscale training buys at the coarse scales. This loads the kept model (the row's ``work_dir``)
with multiscale evaluation switched on (the data manager's default scales), runs the same evaluation as
``ns-eval``, and stores the result in the row as ``image_metrics_all_scales`` (the results file is rewritten
atomically). Training is unchanged: only the scales scored differ.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import yaml

from benchmarks.results_rows import kept_config, load_rows, replace_row, write_atomic


def config_scored_at_every_scale(config_path: Path) -> Path:
    """A copy of the run's config.yml beside it with multiscale evaluation on (same checkpoint directory)."""
    config = yaml.load(config_path.read_text(), Loader=yaml.Loader)
    config.pipeline.datamanager.multiscale = True
    path = config_path.with_name("config_all_scales.yml")
    write_atomic(path, yaml.dump(config))
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", type=Path)
    parser.add_argument("--tag", default=None, help="only rows with this tag")
    parser.add_argument("--method", default=None, help="only rows of this method")
    args = parser.parse_args()

    from tomato_nerf.workflow import evaluate

    rows = load_rows(args.results)
    for row in rows:
        wanted = args.tag in (None, row.get("tag")) and args.method in (None, row["method"])
        if not wanted or row.get("multiscale") or not row["method"].startswith("tomato-nerf") or not row.get("work_dir"):
            continue
        config = kept_config(row)
        if config is None:
            print(f"{row['method']} {row.get('tag')}: no kept model in {row['work_dir']}, skipped")
            continue
        print(f"scoring {row['method']} {row.get('tag') or ''} on {row['scene']} at every scale")
        start = time.perf_counter()
        row["image_metrics_all_scales"] = evaluate(config_scored_at_every_scale(config))
        row["rescored_seconds"] = time.perf_counter() - start
        row["rescored"] = time.strftime("%Y-%m-%dT%H:%M:%S")
        replace_row(args.results, row)
        print(json.dumps({k: round(v, 3) for k, v in row["image_metrics_all_scales"].items() if k.startswith("psnr")}))


if __name__ == "__main__":
    main()
