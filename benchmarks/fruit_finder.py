"""Tune the fruit finder on the tuning plants: score each kept run's cloud and say why each fruit was missed or false.

    python -m benchmarks --blocks traits-tuning --keep-work                    # train the tuning plants (seed 31), once
    python -m benchmarks.fruit_finder [--set fruit.min_inlier_share=0.75 ...] [--cloud-sizes] [--save]

For every row of the tuning block (``benchmarks/results/traits_tuning.jsonl``) whose kept work folder holds its
exported cloud, ``measure_traits`` runs on that cloud with the default options but those given by ``--set
STAGE.FIELD=VALUE`` (a stage of :class:`~tomato_nerf.traits.options.TraitsOptions` and one of its fields, as
``tomato-nerf traits --STAGE.FIELD`` names them; a tuple as 'a,b'), with the fruit sized on the kept model's field
unless ``--cloud-sizes`` (``--set field_probe.surface_fraction=0.15`` tries another skin level), and is scored
against ``traits_truth.json`` (:func:`score_traits`). Printed per plant: count, F1, diameter and height
errors; every false fruit (colour class, diameters, points, distance to the nearest true fruit in its radii) and
every missed true fruit (diameter, stage, how many fruit-coloured points lie within its radius, and of those how
many a found fruit took). ``--save`` appends one row per plant to
``benchmarks/results/fruit_finder.jsonl``. The traits block's plants (seeds 21 / 22) are never read here.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np

from benchmarks.capture_greenhouse import git_commit
from benchmarks.results_rows import kept_config, load_rows
from benchmarks.scenes import get_scene
from tomato_nerf.traits.options import TraitsOptions

REPO = Path(__file__).resolve().parents[1]


def apply_settings(settings: List[str], options: TraitsOptions = TraitsOptions()
                   ) -> Tuple[TraitsOptions, Dict[str, object]]:
    """``STAGE.FIELD=VALUE`` -> ``options`` with that field of that stage replaced (``dataclasses.replace``; the value
    parsed as the field's default is typed, a tuple as 'a,b'), and the settings applied. Field names are
    case-insensitive, so the rows of the module-constant days (``field_probe.SURFACE_FRACTION``) read as they did."""
    applied: Dict[str, object] = {}
    for setting in settings:
        if "=" not in setting or "." not in setting.split("=", 1)[0]:
            raise SystemExit(f"--set {setting}: give STAGE.FIELD=VALUE, e.g. fruit.min_inlier_share=0.75")
        name, value = setting.split("=", 1)
        stage_name, field_name = name.split(".", 1)
        stage_name, field_name = (part.strip().lower().replace("-", "_") for part in (stage_name, field_name))
        stages = {f.name for f in dataclasses.fields(options)}
        if stage_name not in stages:
            raise SystemExit(f"--set {setting}: no stage {stage_name!r} (one of {', '.join(sorted(stages))})")
        stage = getattr(options, stage_name)
        names = {f.name for f in dataclasses.fields(stage)}
        if field_name not in names:
            raise SystemExit(f"--set {setting}: {type(stage).__name__} has no {field_name!r} "
                             f"(one of {', '.join(sorted(names))})")
        default = getattr(stage, field_name)
        kind = type(default[0]) if isinstance(default, tuple) else type(default)
        try:
            parsed = tuple(kind(v) for v in value.split(",")) if isinstance(default, tuple) else kind(value)
        except ValueError:
            raise SystemExit(f"--set {setting}: {field_name} takes {kind.__name__} values like {default}") from None
        options = dataclasses.replace(options, **{stage_name: dataclasses.replace(stage, **{field_name: parsed})})
        applied[f"{stage_name}.{field_name}"] = parsed
    return options, applied


def diagnose(cloud: Path, scene_dir: Path, run_dir: Optional[Path] = None,
             options: TraitsOptions = TraitsOptions()) -> dict:
    """Score the traits of ``cloud`` (measured with ``options``) against the scene's truth, with every false and
    every missed fruit described; a missed fruit's fruit-coloured points (within 1.2 true radii) are judged as if
    they were one cluster. With ``run_dir`` the fruit are sized on its field, as ``tomato-nerf traits RUN`` does."""
    from scipy.spatial import cKDTree

    from tomato_nerf.point_cloud_io import read_ply
    from tomato_nerf.traits.field_density import scene_density
    from tomato_nerf.traits.frame import read_scene_frame
    from tomato_nerf.traits.fruit import judge_cluster
    from tomato_nerf.traits.measure import measure_traits
    from tomato_nerf.traits.outputs import traits_dict
    from tomato_nerf.traits.scoring import score_traits

    truth = json.loads((scene_dir / "traits_truth.json").read_text())
    cloud_data = read_ply(cloud)
    colours = np.asarray(cloud_data.colors)
    result = measure_traits(np.asarray(cloud_data.points), colours, read_scene_frame(scene_dir / "transforms.json"),
                            normals=cloud_data.attributes.get("normals"),
                            density=None if run_dir is None else scene_density(run_dir), options=options)
    data = traits_dict(result, {"input": str(cloud), "kind": "cloud", "cloud": str(cloud)})
    score = score_traits(data, truth)
    metres = float(data["units"]["metric_scale"]["metres_per_unit"])
    found = np.array([f["centre_in_cloud"] for f in data["fruit"]]).reshape(-1, 3) * metres
    true = np.array([f["centre"] for f in truth["fruit"]]).reshape(-1, 3)
    true_radius = np.array([f["equatorial_diameter"] / 2 for f in truth["fruit"]])
    matched_true = {i for i, _ in score["pairs"]}
    matched_found = {j for _, j in score["pairs"]}
    false = []
    for j, fruit in enumerate(data["fruit"]):
        if j in matched_found:
            continue
        gaps = np.linalg.norm(true - found[j], axis=1) / true_radius
        false.append({"diameter_mm": fruit["equatorial_diameter_mm"], "polar_mm": fruit["polar_diameter_mm"],
                      "points": fruit["points"], "stage": fruit["usda_stage"], "height_m": fruit["height_m"],
                      "fit_rms_mm": fruit.get("fit_rms_mm"), "size_from": fruit.get("size_from"),
                      "nearest_true_in_radii": round(float(gaps.min()), 2) if len(gaps) else None})
    masks = result.candidates
    taken = np.zeros(len(result.points), dtype=bool)
    tree = cKDTree(result.points)
    for fruit in result.fruit:  # the points of the found fruit: those within its band of its surface
        near = tree.query_ball_point(fruit.spheroid.centre, 1.15 * max(fruit.spheroid.equatorial_radius, fruit.spheroid.polar_radius))
        taken[near] = True
    missed = []
    for i, fruit in enumerate(truth["fruit"]):
        if i in matched_true:
            continue
        centre = result.frame.apply((true[i] / metres)[None])[0]
        near = np.zeros(len(result.points), dtype=bool)
        near[tree.query_ball_point(centre, 1.2 * true_radius[i] / metres)] = True
        colour = masks.green if fruit["usda_stage"] == "green" else masks.ripening
        own = near & colour
        verdict = "too few points"
        if own.sum() >= options.fruit.min_points:
            members = np.flatnonzero(colour)
            context = (result.points[members], cKDTree(result.points[members]))
            _, verdict = judge_cluster(result.points[own], result.spacing,
                                       options.fruit.max_radius_of_height * result.shape.height, context,
                                       options=options.fruit, fitting=options.spheroid)
            if not isinstance(verdict, str):  # a spheroid: only the sectors' test failed (a cap); rows are JSON
                verdict = f"a cap (only the sectors' test failed), {2000 * verdict.equatorial_radius:.1f} mm"
        missed.append({"diameter_mm": round(1000 * fruit["equatorial_diameter"], 1), "stage": fruit["usda_stage"],
                       "points_near": int(near.sum()), "its_colour_near": int(own.sum()),
                       "any_fruit_colour_near": int((near & masks.any).sum()), "taken_by_found": int((near & taken).sum()),
                       "height_m": round(float(true[i][2]), 3), "judged_alone": verdict})
    matched = [{"diameter_mm": data["fruit"][j]["equatorial_diameter_mm"], "true_mm": round(1000 * truth["fruit"][i]["equatorial_diameter"], 1),
                "points": data["fruit"][j]["points"], "stage": data["fruit"][j]["usda_stage"], "true_stage": truth["fruit"][i]["usda_stage"],
                "size_from": data["fruit"][j].get("size_from")}
               for i, j in score["pairs"]]
    summary = {k: v for k, v in score.items() if k != "pairs"}
    summary["signed_equatorial_errors"] = sorted(
        round(data["fruit"][j]["equatorial_diameter_mm"] / (1000 * truth["fruit"][i]["equatorial_diameter"]) - 1, 3)
        for i, j in score["pairs"])
    return {"score": summary, "matched": matched, "false": false, "missed": missed, "spacing": result.spacing}


def table(rows: List[dict]) -> str:
    """Markdown: one line per saved row (plant, code state, settings, counts, errors)."""
    lines = ["| time | commit | plant | settings | fruit true / found / matched | F1 | false | missed | diameter err eq / polar | height err |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        s = r["score"]
        diameters = "–" if s["median_equatorial_diameter_error"] is None else (
            f"{100 * s['median_equatorial_diameter_error']:.1f} / {100 * s['median_polar_diameter_error']:.1f} %")
        lines.append(f"| {r['time']} | {r.get('commit') or '–'} | {r['scene']} | {r.get('settings') or 'defaults'}{' (sized on the cloud)' if r.get('sizes_from') == 'cloud' else ''} | "
                     f"{s['true_count']} / {s['found_count']} / {s['matched']} | {s['f1']:.2f} | {len(r['false'])} | "
                     f"{len(r['missed'])} | {diameters} | {100 * s['height_error']:.2f} % |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results", type=Path, default=REPO / "benchmarks" / "results" / "traits_tuning.jsonl")
    parser.add_argument("--set", dest="settings", action="append", default=[], metavar="STAGE.FIELD=VALUE",
                        help="override one tuned value, e.g. fruit.min_inlier_share=0.75 (repeatable)")
    parser.add_argument("--budget", type=float, default=600.0, help="only tuning rows of this budget (s)")
    parser.add_argument("--matched", action="store_true", help="list the matched fruit too")
    parser.add_argument("--cloud-sizes", action="store_true", help="size the fruit on the cloud, not on the kept field")
    parser.add_argument("--save", action="store_true", help="append the rows to benchmarks/results/fruit_finder.jsonl")
    args = parser.parse_args()
    options, applied = apply_settings(args.settings)
    rows = [r for r in load_rows(args.results) if r.get("budget_s") == args.budget and r.get("work_dir")]
    for row in rows:
        cloud = Path(row["work_dir"]) / "export" / "point_cloud.ply"
        if not cloud.is_file():
            print(f"{row['scene']}: no kept cloud at {cloud}")
            continue
        config = kept_config(row)
        run_dir = None if args.cloud_sizes or config is None else config.parent
        result = diagnose(cloud, get_scene(row["scene"]).path, run_dir, options)
        s = result["score"]
        print(f"{row['scene']}: true {s['true_count']} found {s['found_count']} matched {s['matched']} "
              f"F1 {s['f1']:.2f}  diameter eq {s['median_equatorial_diameter_error']} polar "
              f"{s['median_polar_diameter_error']}  height {s['height_error']:.4f}\n  signed equatorial errors "
              f"{s['signed_equatorial_errors']}")
        if args.matched:
            for item in result["matched"]:
                print("  found ", item)
        for item in result["false"]:
            print("  false ", item)
        for item in result["missed"]:
            print("  missed", item)
        if args.save:
            out = {"time": datetime.datetime.now().isoformat(timespec="seconds"), "commit": git_commit(), "scene": row["scene"],
                   "budget_s": row["budget_s"], "work_dir": row["work_dir"], "settings": applied,
                   "sizes_from": "cloud" if run_dir is None else "field", **result}
            with (REPO / "benchmarks" / "results" / "fruit_finder.jsonl").open("a") as handle:
                handle.write(json.dumps(out) + "\n")


if __name__ == "__main__":
    main()
