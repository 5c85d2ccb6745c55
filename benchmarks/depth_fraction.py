"""Which depth does the exported cloud take from a ray? The fraction of accumulated weight, measured on kept runs.

    python -m benchmarks --blocks traits-tuning --keep-work            # train the tuning plants (seed 31), once
    python -m benchmarks.depth_fraction [--fractions 0.5 0.35 0.25 0.2] [--results benchmarks/results/traits_tuning.jsonl]

ns-export takes each point at the model's ``depth`` output: the distance where the ray's accumulated weight
reaches ``surface_depth_fraction`` (``tomato_nerf.model_components.rendering.depth_at_fraction``; nerfstudio's
median depth is 0.5). For every kept run of the results file and every fraction, the run's cloud is exported
again (100k points, one export at a time), compared with the true surface and measured by ``tomato-nerf traits``
against the scene's truth. One row per run x fraction goes to ``benchmarks/results/depth_fraction.jsonl``; a
table is printed. The plants are the tuning block's (seed 31): the traits block's seeds 21 / 22 stay unseen.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Iterator, List

from benchmarks.results_rows import kept_config, load_rows
from benchmarks.run_one import cloud_accuracy, traits_row
from benchmarks.scenes import get_scene

REPO = Path(__file__).resolve().parents[1]
OUTPUT = REPO / "benchmarks" / "results" / "depth_fraction.jsonl"


@contextlib.contextmanager
def surface_depth_fraction(fraction: float) -> Iterator[None]:
    """Every TomatoNeRFModel set up inside renders its depth at ``fraction``, whatever its config.yml holds (runs
    trained before the field existed have none; later ones store their own): set on the model's config as it is
    built, inside ns-export's own loading."""
    from tomato_nerf.models.tomato_nerf import TomatoNeRFModel

    populate = TomatoNeRFModel.populate_modules

    def populate_at_fraction(model, *args, **kwargs):
        model.config.surface_depth_fraction = fraction
        return populate(model, *args, **kwargs)

    TomatoNeRFModel.populate_modules = populate_at_fraction
    try:
        yield
    finally:
        TomatoNeRFModel.populate_modules = populate


def measure(row: dict, fraction: float, points: int) -> dict:
    """Export ``row``'s kept model with ``surface_depth_fraction = fraction``; its cloud and traits numbers."""
    config = kept_config(row)
    scene = get_scene(row["scene"])
    if config is None or scene.traits_truth is None:
        raise FileNotFoundError(f"{row['scene']}: no kept model in {row.get('work_dir')} or no traits truth")
    load = os.getloadavg()[0]
    start = time.perf_counter()
    with surface_depth_fraction(fraction), tempfile.TemporaryDirectory(prefix="depth_fraction_") as work:
        cloud = cloud_accuracy(config, scene, Path(work), points, row["method"])
        traits = traits_row(Path(work) / "export" / "point_cloud.ply", scene, Path(work), config.parent)
    return {
        "scene": row["scene"], "method": row["method"], "budget_s": row["budget_s"], "iterations": row.get("iterations"),
        "surface_depth_fraction": fraction, "points": points, "cloud_metrics": cloud, "traits": traits,
        "seconds": time.perf_counter() - start, "load_average_at_start": load, "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }


def table(rows: List[dict]) -> str:
    lines = ["| plant | fraction | C2C pred->truth mean / median mm | truth->pred mean mm | F@1 % | fruit true / found / matched | diameter err eq / polar | height err |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        c, t = r["cloud_metrics"], r["traits"]
        lines.append(
            f"| {r['scene']} | {r['surface_depth_fraction']:g} | {c['pred_to_truth_mm']['mean']:.2f} / {c['pred_to_truth_mm']['median']:.2f} "
            f"| {c['truth_to_pred_mm']['mean']:.2f} | {c['fscore'][0]['fscore']:.3f} | {t.get('true_count')} / {t.get('found_count')} / {t.get('matched')} "
            f"| {100 * t['median_equatorial_diameter_error']:.1f} / {100 * t['median_polar_diameter_error']:.1f} % | {100 * t['height_error']:.2f} % |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results", type=Path, default=REPO / "benchmarks" / "results" / "traits_tuning.jsonl")
    parser.add_argument("--fractions", type=float, nargs="+", default=[0.5, 0.35, 0.25, 0.2])
    parser.add_argument("--points", type=int, default=100_000)
    parser.add_argument("--output", type=Path, default=OUTPUT)
    parser.add_argument("--scenes", nargs="+", default=None, help="only rows of these scenes")
    args = parser.parse_args()
    rows = [r for r in load_rows(args.results) if r.get("work_dir") and Path(r["work_dir"]).is_dir()]
    rows = [r for r in rows if args.scenes is None or r["scene"] in args.scenes]
    done: List[dict] = []
    for row in rows:
        for fraction in args.fractions:
            print(f"{row['scene']}: surface_depth_fraction {fraction:g}", flush=True)
            result = measure(row, fraction, args.points)
            with args.output.open("a") as handle:
                handle.write(json.dumps(result, default=str) + "\n")
            done.append(result)
    print(table(done))


if __name__ == "__main__":
    main()
