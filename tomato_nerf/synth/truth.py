"""``traits_truth.json``: the traits of the target plant as the generator built it (metres, z up, ground z = 0).

What ``tomato-nerf traits`` estimates from a cloud, known exactly here: every fruit (centre, radii, equatorial
and polar diameter, volume, body colour and its USDA stage, truss) and the plant's height from the pot base
(z = 0) to its highest point. Fruit are spheroids ``(r, r, r_z)`` with the polar axis along +z.

The plant's structure as a grower registers it (:func:`structure_truth`): the main stem's length along its axis
from the soil to the head, the internodes between consecutive leaf nodes (arc length along the stem), the stem
diameter below the head where the traits register it (:class:`tomato_nerf.traits.options.StructureOptions`), every
leaf (node height, length from the node to the terminal leaflet's tip, one-sided blade area) and every truss (node
height, fruit set).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from tomato_nerf.synth.materials import RIPE_COLOURS
from tomato_nerf.synth.plant import RIPENESS, Plant
from tomato_nerf.traits.options import StructureOptions
from tomato_nerf.traits.ripeness import hue_angle, lab_of, usda_stage

TRUTH_FILE = "traits_truth.json"
REGISTERED = StructureOptions()
"""Where the stem diameter is registered and which leaves count as grown: the truth registers what the traits
measure, with the same values (the base on a stem shorter than ``diameter_below_head``)."""


def structure_truth(plant: Plant) -> dict:
    """The stem, internodes, leaves and trusses of ``plant`` (module docstring; metres, m^2)."""
    stem = plant.stem
    base, head = float(stem.centreline[0, 2]), float(stem.centreline[-1, 2])
    at = max(base, head - REGISTERED.diameter_below_head)
    areas = plant.leaflets.areas()
    along = [stem.length_to(leaf.height) for leaf in stem.leaves]
    leaves = [{"node_height": leaf.height, "length": leaf.length,
               "one_sided_area": float(areas[leaf.leaflets[0]:leaf.leaflets[1]].sum())} for leaf in stem.leaves]
    return {
        "main_stem_length": stem.length_to(head),
        "stem_base_z": base,
        "head_z": head,
        "stem_diameter": {"height": at, "below_head": head - at, "diameter": stem.diameter_at(at)},
        "internode_lengths": [float(b - a) for a, b in zip(along[:-1], along[1:])],
        "leaf_count": len(leaves),
        "leaf_count_long": sum(1 for leaf in leaves if leaf["length"] >= REGISTERED.long_leaf),
        "leaf_area": float(sum(leaf["one_sided_area"] for leaf in leaves)),
        "leaves": leaves,
        "trusses": [{"node_height": truss.height, "fruit_count": truss.fruit} for truss in stem.trusses],
    }


def plant_truth(plant: Plant) -> dict:
    """The truth record of ``plant``; a fruit's colour is its body albedo (sRGB) before blotches, shoulder and calyx."""
    lo, hi = plant.aabb()
    canopy_lo, canopy_hi = plant.aabb(include_pot=False)
    shade = plant.attrs["fruit"]["shade"]
    fruit = []
    for index, info in enumerate(plant.fruit_info):
        r, _, rz = info.radii
        colour = np.clip(RIPE_COLOURS[RIPENESS.index(info.ripeness)] * shade[index], 0.0, 1.0)
        hue = float(hue_angle(lab_of(colour[None]))[0])
        fruit.append(
            {
                "id": index,
                "centre": [float(v) for v in info.center],
                "radii": [float(v) for v in info.radii],
                "equatorial_diameter": 2.0 * r,
                "polar_diameter": 2.0 * rz,
                "volume": 4.0 / 3.0 * math.pi * r * r * rz,
                "colour_rgb": [float(v) for v in colour],
                "hue_deg": hue,
                "usda_stage": usda_stage(hue),
                "ripeness": info.ripeness,
                "truss": int(info.truss),
                **({"key": info.key} if info.key else {}),
            }
        )
    return {
        "generator": "tomato-nerf synth",
        "kind": plant.kind,
        "seed": plant.seed,
        "units": "metres",
        "up": [0.0, 0.0, 1.0],
        "ground_z": float(lo[2]),
        "plant_height": float(hi[2] - lo[2]),
        "plant_height_definition": "pot base (z = 0) to the highest point of the plant, along +z",
        "stem_top": plant.stem_top,
        **({"age_days": plant.age_days} if plant.age_days is not None else {}),
        "canopy_bbox_min": canopy_lo.tolist(),
        "canopy_bbox_max": canopy_hi.tolist(),
        "truss_count": len({f["truss"] for f in fruit}),
        "fruit_count": len(fruit),
        "fruit": fruit,
        "structure": structure_truth(plant),
    }


def write_truth(path: Path, plant: Plant) -> None:
    Path(path).write_text(json.dumps(plant_truth(plant), indent=1))
