"""``traits_truth.json``: the traits of the target plant as the generator built it (metres, z up, ground z = 0).

What ``tomato-nerf traits`` estimates from a cloud, known exactly here: every fruit (centre, radii, equatorial
and polar diameter, volume, body colour and its USDA stage, truss) and the plant's height from the pot base
(z = 0) to its highest point. Fruit are spheroids ``(r, r, r_z)`` with the polar axis along +z.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from tomato_nerf.synth.materials import RIPE_COLOURS
from tomato_nerf.synth.plant import RIPENESS, Plant
from tomato_nerf.traits.ripeness import hue_angle, lab_of, usda_stage

TRUTH_FILE = "traits_truth.json"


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
        "canopy_bbox_min": canopy_lo.tolist(),
        "canopy_bbox_max": canopy_hi.tolist(),
        "truss_count": len({f["truss"] for f in fruit}),
        "fruit_count": len(fruit),
        "fruit": fruit,
    }


def write_truth(path: Path, plant: Plant) -> None:
    Path(path).write_text(json.dumps(plant_truth(plant), indent=1))
