"""Score a traits.json against a synthetic scene's traits_truth.json (for tests and benchmarks).

Fruit are matched one to one (Hungarian assignment, scipy) on a gated centre distance: a pair counts when the
estimated centre lies within the true fruit's equatorial radius of the true centre, and a pair beyond it costs more
than any set of valid pairs together, so the assignment first matches as many fruit as it can, then the closest.
(On the raw distance a far false fruit can buy a smaller total by taking a true fruit's partner: true A at 0 and B
at 3, radius 1, found x at 0.5 and y at -10 -> raw picks B-x, A-y and matches nothing.) Precision = matched / found,
recall = matched / true; diameter errors are relative, |estimate - truth| / truth, over the matched pairs; the plant
height error is relative too. The truth is in metres, so the traits must be metric.

The fruit are matched in the truth's frame: a synth scene's cloud is in it already (``centre_in_cloud`` x the
traits' metres per unit); a cloud in another frame (a process-data scene's) is matched through ``cloud_to_truth``,
the 4x4 similarity from the cloud's coordinates to the truth's. That map only says which fruit is which: the
diameters and the height are the traits' own, in the cloud's metric scale (a marker's), so a wrong metric scale
shows in their errors.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable, Dict, Optional, Sequence

import numpy as np
from jaxtyping import Float

from tomato_nerf.errors import InputError
from tomato_nerf.traits.options import TraitsOptions


def _matched_pairs(true: np.ndarray, radius: np.ndarray, found: np.ndarray) -> list:
    """Most (true, found) pairs with |centre - true centre| <= true radius, the closest of such sets."""
    from scipy.optimize import linear_sum_assignment

    distance = np.linalg.norm(true[:, None, :] - found[None, :, :], axis=-1)
    valid = distance <= radius[:, None]
    beyond = 1.0 + float(np.sum(radius))  # more than any sum of valid distances
    rows, cols = linear_sum_assignment(np.where(valid, distance, beyond))
    return [(int(i), int(j)) for i, j in zip(rows, cols) if valid[i, j]]


def found_centres(traits: Dict[str, Any], cloud_to_truth: Optional[Sequence[Sequence[float]]] = None) -> Float[np.ndarray, "n 3"]:
    """The found fruit's centres in the truth's frame (metres): ``centre_in_cloud`` mapped by ``cloud_to_truth`` (a
    4x4 similarity from the cloud's coordinates), or, without it, scaled by the traits' metres per unit."""
    centres = np.array([f["centre_in_cloud"] for f in traits["fruit"]], dtype=np.float64).reshape(-1, 3)
    if cloud_to_truth is None:
        return centres * float(traits["units"]["metric_scale"]["metres_per_unit"])
    matrix = np.asarray(cloud_to_truth, dtype=np.float64)
    return centres @ matrix[:3, :3].T + matrix[:3, 3]


def score_traits(traits: Dict[str, Any], truth: Dict[str, Any],
                 cloud_to_truth: Optional[Sequence[Sequence[float]]] = None) -> Dict[str, Any]:
    """``traits`` (a traits.json) against ``truth`` (a traits_truth.json), fruit matched in the truth's frame
    (``cloud_to_truth``: the cloud's coordinates -> the truth's, for a cloud in another frame; module docstring)."""
    if not traits["units"]["metric"]:
        raise InputError("traits are in relative units: a score against the truth (metres) needs a metric scale")
    found = found_centres(traits, cloud_to_truth)
    true = np.array([f["centre"] for f in truth["fruit"]], dtype=np.float64).reshape(-1, 3)
    radius = np.array([f["equatorial_diameter"] / 2 for f in truth["fruit"]])
    pairs = []
    if len(found) and len(true):
        pairs = _matched_pairs(true, radius, found)
    eq = [abs(traits["fruit"][j]["equatorial_diameter_mm"] / 1000 - truth["fruit"][i]["equatorial_diameter"])
          / truth["fruit"][i]["equatorial_diameter"] for i, j in pairs]
    polar = [abs(traits["fruit"][j]["polar_diameter_mm"] / 1000 - truth["fruit"][i]["polar_diameter"])
             / truth["fruit"][i]["polar_diameter"] for i, j in pairs]
    stage = [traits["fruit"][j]["usda_stage"] == truth["fruit"][i]["usda_stage"] for i, j in pairs]
    precision = len(pairs) / len(found) if len(found) else 0.0
    recall = len(pairs) / len(true) if len(true) else 0.0
    height = traits["plant"]["height_m"]
    return {
        "true_count": len(true),
        "found_count": len(found),
        "matched": len(pairs),
        "precision": precision,
        "recall": recall,
        "f1": 2 * precision * recall / (precision + recall) if precision + recall else 0.0,
        "median_equatorial_diameter_error": float(np.median(eq)) if eq else None,
        "max_equatorial_diameter_error": float(np.max(eq)) if eq else None,
        "median_polar_diameter_error": float(np.median(polar)) if polar else None,
        "stage_agreement": float(np.mean(stage)) if stage else None,
        "height_error": abs(height - truth["plant_height"]) / truth["plant_height"],
        "pairs": [(int(i), int(j)) for i, j in pairs],
    }


def traits_against_truth(cloud: Path, scene: Path, output_dir: Path, title: str,
                         progress: Optional[Callable[[str], None]] = None, run_dir: Optional[Path] = None,
                         options: TraitsOptions = TraitsOptions(), truth: Optional[Path] = None,
                         cloud_to_truth: Optional[Sequence[Sequence[float]]] = None) -> Dict[str, Any]:
    """Measure ``cloud`` (in the scene's frame, its transforms.json giving the up axis and the metric scale; fruit
    sized on ``run_dir``'s field when given) into ``output_dir`` (traits.json / .csv / .png) with ``options`` and
    score it against ``truth`` (a synth traits_truth.json; default the scene's own), the fruit matched through
    ``cloud_to_truth`` when the scene's frame is not the truth's (:func:`score_traits`):
    ``{"measured": traits, "against_truth": score}``. A cloud the traits cannot
    read (no fruit-coloured points) gives ``{"error": line}``: a reconstruction without fruit is a result, not a crash.
    """
    from tomato_nerf.traits.command import write_scene_traits

    try:
        data = write_scene_traits(cloud, scene, output_dir, title, progress, run_dir, options)
    except InputError as error:
        return {"error": str(error)}
    truth_path = scene / "traits_truth.json" if truth is None else Path(truth)
    score = score_traits(data, json.loads(truth_path.read_text()), cloud_to_truth)
    return {"measured": data, "against_truth": {k: v for k, v in score.items() if k != "pairs"}}
