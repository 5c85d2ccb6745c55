"""The plant's structure truth (`truth.structure_truth`): stem, internodes, leaves and trusses as the generator built them."""

from __future__ import annotations

import numpy as np
import pytest

from tomato_nerf.synth.plant import PART_STEM, ROLE_MAIN_STEM, build_plant
from tomato_nerf.synth.truth import REGISTERED, plant_truth


@pytest.mark.parametrize("kind,seed,stem_top", [("tomato", 0, None), ("cherry", 3, None), ("tomato", 7, 1.8)])
def test_stem_and_internodes_add_up_along_the_rendered_axis(kind, seed, stem_top):
    plant = build_plant(kind, seed, stem_top)
    truth = plant_truth(plant)["structure"]
    main = plant.attrs["stalks"]["role"] == ROLE_MAIN_STEM
    axis_length = float(np.linalg.norm(plant.stalks.b[main] - plant.stalks.a[main], axis=1).sum())
    assert truth["main_stem_length"] == pytest.approx(axis_length, rel=1e-9)  # the capsules' axes, soil to head
    assert truth["main_stem_length"] >= truth["head_z"] - truth["stem_base_z"]  # a bent stem is longer than its rise
    nodes = [leaf["node_height"] for leaf in truth["leaves"]]
    assert nodes == sorted(nodes) and len(truth["internode_lengths"]) == len(nodes) - 1
    # internodes are arc lengths: together at least the rise from the first node to the last, at most 5 % more
    rise = nodes[-1] - nodes[0]
    assert rise <= sum(truth["internode_lengths"]) <= 1.05 * rise
    assert min(truth["internode_lengths"]) > 0


def test_leaves_trusses_and_the_stem_diameter_match_the_primitives():
    plant = build_plant("tomato", 0)
    truth = plant_truth(plant)
    structure = truth["structure"]
    assert structure["leaf_count"] == len(plant.stem.leaves) and structure["leaf_count"] >= 10
    # every leaflet belongs to exactly one leaf: the leaves' areas add up to all blades' one-sided area
    assert structure["leaf_area"] == pytest.approx(float(plant.leaflets.areas().sum()), rel=1e-9)
    assert all(0.2 < leaf["length"] < 0.7 and 0.005 < leaf["one_sided_area"] < 0.08 for leaf in structure["leaves"])
    assert sum(t["fruit_count"] for t in structure["trusses"]) == truth["fruit_count"]
    assert len(structure["trusses"]) == truth["truss_count"]
    # the stem tapers from its base to the head; the diameter is read where the registration says
    diameter = structure["stem_diameter"]
    assert diameter["below_head"] == pytest.approx(REGISTERED.diameter_below_head)
    radii = plant.stalks.r[(plant.attrs["stalks"]["role"] == ROLE_MAIN_STEM) & (plant.part_of("stalks") == PART_STEM)]
    assert 2 * radii.min() <= diameter["diameter"] <= 2 * radii.max()
    assert diameter["diameter"] < 2 * radii[0]


def test_a_seedling_has_no_trusses_and_its_diameter_is_read_at_the_base():
    structure = plant_truth(build_plant("tomato", 7, 0.3))["structure"]
    assert structure["trusses"] == [] and structure["leaf_count"] >= 3
    assert structure["stem_diameter"]["height"] == pytest.approx(structure["stem_base_z"])
