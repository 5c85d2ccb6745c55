"""`tomato-nerf synth` writes the plant's true traits and says its scene is metric."""

from __future__ import annotations

import json
import math

import numpy as np

from tomato_nerf.synth.surface_points import read_ply


def test_truth_lists_every_fruit_of_the_plant(tomato_scene):
    truth = json.loads((tomato_scene / "traits_truth.json").read_text())
    scene = json.loads((tomato_scene / "scene.json").read_text())
    assert truth["fruit_count"] == len(truth["fruit"]) == scene["fruit_count"] == len(scene["fruit"])
    assert math.isclose(truth["plant_height"], scene["plant_height"], rel_tol=1e-12) and truth["ground_z"] == 0.0
    cloud = read_ply(tomato_scene / "gt_points.ply")
    # the true surface reaches the stated height (sampled: within 2 mm of it) and no higher
    assert truth["plant_height"] - 0.002 < cloud.points[:, 2].max() <= truth["plant_height"] + 1e-6
    for fruit, meta in zip(truth["fruit"], scene["fruit"]):
        r, _, rz = meta["radii"]
        assert fruit["centre"] == meta["center"] and fruit["truss"] == meta["truss"]
        assert math.isclose(fruit["equatorial_diameter"], 2 * r) and math.isclose(fruit["polar_diameter"], 2 * rz)
        assert math.isclose(fruit["volume"], 4 / 3 * math.pi * r * r * rz)
        # the fruit's own surface points lie on the stated spheroid
        on = cloud.points[(cloud.instance == fruit["id"]) & (cloud.part == 3)] - np.array(fruit["centre"])
        rho = np.sqrt((on[:, 0] ** 2 + on[:, 1] ** 2) / r**2 + on[:, 2] ** 2 / rz**2)
        np.testing.assert_allclose(rho, 1.0, atol=1e-4)
    stages = {f["ripeness"]: set() for f in truth["fruit"]}
    for f in truth["fruit"]:
        stages[f["ripeness"]].add(f["usda_stage"])
    assert stages["red"] == {"red"} and stages["green"] == {"green"}
    assert stages.get("orange", {"pink"}) <= {"pink", "light red"}


def test_transforms_json_says_the_scene_is_metric(tomato_scene):
    meta = json.loads((tomato_scene / "transforms.json").read_text())
    assert meta["metric_scale"] == {"metres_per_unit": 1.0, "uncertainty": 0.0, "source": "synthetic"}
