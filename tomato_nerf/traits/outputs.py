"""traits.json (every trait with its unit and how it was estimated) and traits.csv (one row per fruit).

Units follow the scene: with a metric scale, plant lengths in m, fruit diameters in mm, fruit volumes in cm^3
and the hull volume in litres; without one, every length is in the cloud's own units and every key and
column says ``rel`` (relative units), never mm.
"""

from __future__ import annotations

import csv
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any, Dict, Optional

from tomato_nerf.traits.field_probe import field_method
from tomato_nerf.traits.fruit import cluster_method
from tomato_nerf.traits.measure import TraitsResult, green_method
from tomato_nerf.traits.options import TraitsOptions
from tomato_nerf.traits.plant_shape import HEIGHT_METHOD, HULL_METHOD, WIDTH_METHOD
from tomato_nerf.traits.ripeness import HUE_METHOD
from tomato_nerf.traits.segmentation import segmentation_method
from tomato_nerf.traits.stem import structure_method
from tomato_nerf.traits.trusses import truss_method


def estimates(options: TraitsOptions) -> Dict[str, str]:
    """How every trait was estimated, formatted from the ``options`` that ran (traits.json's ``estimates``)."""
    return {
        "all": "every trait is an estimate from the point cloud; none is a manual measurement",
        "height": HEIGHT_METHOD,
        "canopy_width": WIDTH_METHOD,
        "convex_hull_volume": HULL_METHOD,
        "fruit_segmentation": f"{segmentation_method(options.segmentation)}; {green_method(options.green)}",
        "fruit_clusters": cluster_method(options.fruit),
        "fruit_size_and_volume": "spheroid (vertical polar axis) fitted to the fruit's points: equatorial diameter "
        f"2a, polar diameter 2c, volume 4/3 pi a^2 c; {field_method(options.field_probe)}",
        "ripeness": HUE_METHOD,
        "truss": truss_method(options.trusses),
        "structure": structure_method(options.structure),
    }


def options_dict(options: TraitsOptions) -> Dict[str, Any]:
    """``options`` as traits.json writes them: a dict per stage, tuples as lists."""
    return json.loads(json.dumps(asdict(options)))


def unit_names(metric: bool) -> Dict[str, str]:
    """Key suffixes / unit names: length (plant), size (fruit), volume (fruit), hull volume."""
    if metric:
        return {"length": "m", "size": "mm", "volume": "cm3", "hull": "litres"}
    return {"length": "rel", "size": "rel", "volume": "rel3", "hull": "rel3"}


def fruit_rows(result: TraitsResult) -> list[Dict[str, Any]]:
    """One dict per fruit, keys carrying their units (plant frame: z = height above the ground)."""
    metric = result.scene.units.metric
    u = unit_names(metric)
    size, volume = (1000.0, 1e6) if metric else (1.0, 1.0)
    rows = []
    for number, fruit in enumerate(result.fruit, start=1):
        s = fruit.spheroid
        rows.append({
            "fruit": number,
            "truss": fruit.truss,
            f"x_{u['length']}": round(float(s.centre[0]), 5),
            f"y_{u['length']}": round(float(s.centre[1]), 5),
            f"height_{u['length']}": round(float(s.centre[2]), 5),
            f"equatorial_diameter_{u['size']}": round(2 * s.equatorial_radius * size, 3 if metric else 6),
            f"polar_diameter_{u['size']}": round(2 * s.polar_radius * size, 3 if metric else 6),
            f"volume_{u['volume']}": round(s.volume * volume, 3 if metric else 9),
            "usda_stage": fruit.stage,
            "hue_deg": round(fruit.hue_deg, 1),
            "red": round(float(fruit.colour_rgb[0]), 3),
            "green": round(float(fruit.colour_rgb[1]), 3),
            "blue": round(float(fruit.colour_rgb[2]), 3),
            "points": fruit.points,
            "size_from": fruit.size_source,
            "fit_rms_" + u["size"]: round(s.rms * size, 3 if metric else 6),
            "centre_in_cloud": [round(float(v), 6) for v in fruit.centre_cloud],
        })
    return rows


def structure_dict(result: TraitsResult) -> Optional[Dict[str, Any]]:
    """The stem, its nodes and leaves (metres, mm for the stem's diameter, m2 for areas), or None."""
    structure, options = result.structure, result.options.structure
    if structure is None:
        return None
    leaves = structure.leaves
    return {
        "stem_length_m": round(structure.stem_length, 4),
        "stem_base_m": [round(float(v), 4) for v in structure.stem_base],
        "head_m": [round(float(v), 4) for v in structure.head],
        "stem_diameter_mm": None if structure.stem_diameter is None else round(1000 * structure.stem_diameter, 2),
        "stem_diameter_below_head_m": options.diameter_below_head,
        "leaf_count": len(leaves),
        "leaf_count_long": structure.grown_leaf_count(options.long_leaf),
        "long_leaf_m": options.long_leaf,
        "leaf_area_m2": round(sum(leaf.area for leaf in leaves), 5),
        "internode_lengths_m": [round(length, 4) for length in structure.internodes],
        "leaves": [{"node_height_m": round(leaf.node_height, 4), "length_m": round(leaf.length, 4),
                    "area_m2": round(leaf.area, 5)} for leaf in leaves],
        "truss_nodes_m": [round(organ.node_height, 4) for organ in structure.organs if organ.kind == "truss"],
    }


def traits_dict(result: TraitsResult, source: Dict[str, Any]) -> Dict[str, Any]:
    units = result.scene.units
    u = unit_names(units.metric)
    hull = result.shape.hull_volume * (1000.0 if units.metric else 1.0)
    stages: Dict[str, int] = {}
    for fruit in result.fruit:
        stages[fruit.stage] = stages.get(fruit.stage, 0) + 1
    return {
        "source": source,
        "units": {
            "metric": units.metric,
            "plant_lengths": units.length_unit,
            "fruit_sizes": units.small_unit,
            "fruit_volumes": "cm3" if units.metric else "relative units cubed",
            "metric_scale": None if not units.metric else {
                "metres_per_unit": units.metres_per_unit, "uncertainty": units.uncertainty, "source": units.source},
            "note": "lengths in metres from the scene's metric scale" if units.metric else
            "relative units: the scene has no metric scale (transforms.json 'metric_scale'), so no length is in mm or m",
        },
        "frame": {
            "up_in_cloud": [float(v) for v in result.scene.up],
            "up_method": result.scene.up_source,
            "ground": "z = 0 at the lowest point of the cloud after outlier removal (pot base or ground)",
            "cloud_to_plant": {"rotation": result.frame.rotation.tolist(), "scale": result.frame.scale,
                               "offset": result.frame.offset.tolist()},
        },
        "plant": {
            f"height_{u['length']}": round(result.shape.height, 6),
            f"canopy_width_{u['length']}": round(result.shape.canopy_width, 6),
            f"convex_hull_volume_{u['hull']}": round(hull, 6),
        },
        "fruit_count": len(result.fruit),
        "truss_count": len({fruit.truss for fruit in result.fruit}),
        "fruit_by_usda_stage": stages,
        "fruit": fruit_rows(result),
        "estimates": estimates(result.options),
        "options": options_dict(result.options),
        "structure": structure_dict(result),
        "cloud": {"input_points": result.input_points, "after_outlier_removal": len(result.points),
                  "fruit_coloured_points": result.fruit_coloured_points,
                  "neighbour_spacing": round(result.spacing, 8)},
        "notes": result.notes,
    }


def write_json(path: Path, data: Dict[str, Any]) -> None:
    Path(path).write_text(json.dumps(data, indent=1))


def write_csv(path: Path, result: TraitsResult) -> None:
    rows = fruit_rows(result)
    u = unit_names(result.scene.units.metric)
    header = list(rows[0]) if rows else ["fruit", "truss", f"equatorial_diameter_{u['size']}", "usda_stage"]
    with open(path, "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=header)
        writer.writeheader()
        for row in rows:
            writer.writerow({**row, "centre_in_cloud": " ".join(str(v) for v in row["centre_in_cloud"])})
