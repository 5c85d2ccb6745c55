"""The stem and leaf traits (`traits.stem.plant_structure`) on synthetic plants' true surfaces, against their truth.

    .venv/bin/python -m benchmarks.structure                      # tuning plants
    .venv/bin/python -m benchmarks.structure --split release      # once, at the end of a round

For every plant (kind, seed, age of ``synth --age``): its true surface sampled (``points`` points, as ``synth``'s
gt_points.ply), the true fruit centres given (the fruit finder's part is scored elsewhere), and the structure
scored against ``traits_truth.json``'s: main-stem length, stem diameter, grown leaves (>= 10 cm) counted, each
found leaf matched to the true node nearest in height (within 3 cm) for its node, length and area, the
internodes between matched consecutive nodes, and the leaf area summed. No radiance field: this is the measuring
step alone, the bound on what the chain can give. One JSON row per plant is appended to
``benchmarks/results/structure.jsonl`` and printed.
"""

from __future__ import annotations

import datetime
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Literal, Tuple

import numpy as np
import tyro

from benchmarks.capture_greenhouse import cpu_name, git_commit

ROOT = Path(__file__).resolve().parents[1]
SPLITS: Dict[str, List[Tuple[str, int, float]]] = {
    "tuning": [("tomato", 3, 35.0), ("tomato", 5, 30.0), ("tomato", 5, 37.0), ("tomato", 8, 28.0), ("cherry", 11, 42.0)],
    "release": [("tomato", 1101, 30.0), ("tomato", 1101, 37.0), ("tomato", 1102, 42.0), ("cherry", 1103, 35.0)],
}
"""(kind, seed, age in days) of each split's plants (release: never looked at while the method is made)."""
NODE_MATCH = 0.03
"""A found leaf is matched to the true node nearest in height when it lies within this (m)."""


@dataclass
class Benchmark:
    """Stem and leaf traits on synthetic plants' true surfaces."""

    split: Literal["tuning", "release"] = "tuning"
    points: int = 100_000
    """Surface points sampled per plant."""
    output: Path = ROOT / "benchmarks" / "results" / "structure.jsonl"


def score_plant(kind: str, seed: int, age: float, points: int) -> dict:
    """One row: the structure of the plant ``synth --kind KIND --seed SEED --age AGE`` against its truth."""
    from tomato_nerf.synth.growth import grown_plant
    from tomato_nerf.synth.surface_points import sample_surface
    from tomato_nerf.synth.truth import structure_truth
    from tomato_nerf.traits.options import StructureOptions
    from tomato_nerf.traits.stem import plant_structure

    plant = grown_plant(kind, seed, age)
    truth = structure_truth(plant)
    cloud = sample_surface(plant, points, seed)
    start = time.perf_counter()
    found = plant_structure(cloud.points, [f.center for f in plant.fruit_info], [f.radii[0] for f in plant.fruit_info])
    seconds = time.perf_counter() - start
    row = {"kind": kind, "seed": seed, "age_days": age, "points": len(cloud.points), "seconds": round(seconds, 2),
           "true_stem_length": truth["main_stem_length"], "true_leaf_count_long": truth["leaf_count_long"]}
    if found is None:
        return {**row, "error": "no stem found"}
    nodes = np.array([leaf["node_height"] for leaf in truth["leaves"]])
    matched = {}
    for leaf in found.leaves:
        k = int(np.argmin(np.abs(nodes - leaf.node_height)))
        if abs(nodes[k] - leaf.node_height) <= NODE_MATCH and k not in matched:
            matched[k] = leaf
    lengths = [abs(leaf.length - truth["leaves"][k]["length"]) / truth["leaves"][k]["length"] for k, leaf in matched.items()]
    internodes = [abs((matched[k + 1].node_arc - matched[k].node_arc) - truth["internode_lengths"][k]) /
                  truth["internode_lengths"][k] for k in matched if k + 1 in matched]
    true_diameter = truth["stem_diameter"]["diameter"]
    grown = found.grown_leaf_count(StructureOptions().long_leaf)
    return {
        **row,
        "stem_length": found.stem_length,
        "stem_length_error": found.stem_length / truth["main_stem_length"] - 1.0,
        "stem_diameter_error": None if found.stem_diameter is None else found.stem_diameter / true_diameter - 1.0,
        "leaf_count_long": grown,
        "leaf_count_long_error": grown - truth["leaf_count_long"],
        "nodes_matched": len(matched), "true_nodes": len(nodes), "leaves_found": len(found.leaves),
        "leaf_length_error_median": float(np.median(lengths)) if lengths else None,
        "internode_error_median": float(np.median(internodes)) if internodes else None,
        "leaf_area_error": sum(leaf.area for leaf in found.leaves) / truth["leaf_area"] - 1.0,
    }


def main(bench: Benchmark) -> None:
    from tomato_nerf.progress import progress_bar

    plants = SPLITS[bench.split]
    bench.output.parent.mkdir(parents=True, exist_ok=True)
    with progress_bar() as progress:
        for kind, seed, age in progress.track(plants, description=f"Structure of {len(plants)} {bench.split} plants"):
            load = os.getloadavg()
            row = {"benchmark": "structure", "time": datetime.datetime.now().isoformat(timespec="seconds"),
                   "split": bench.split, "world": "synth", "commit": git_commit(),
                   "machine": {"cpu": cpu_name(), "cores": os.cpu_count()}, "load_average_start": [round(x, 2) for x in load],
                   **score_plant(kind, seed, age, bench.points)}
            with open(bench.output, "a") as stream:
                stream.write(json.dumps(row) + "\n")
            print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()
                              if k not in ("machine", "time", "load_average_start")}))


if __name__ == "__main__":
    main(tyro.cli(Benchmark))
