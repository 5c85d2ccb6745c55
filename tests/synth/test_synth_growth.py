"""A plant that grows (`synth.growth.grown_plant`): a week later the same seed keeps its old organs and adds new ones."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tomato_nerf.errors import InputError
from tomato_nerf.synth.scene import make_scene

from tomato_nerf.synth.growth import GrowthParameters, grown_plant, smoothstep
from tomato_nerf.synth.plant import RIPENESS
from tomato_nerf.synth.truth import plant_truth, structure_truth

GROWTH = GrowthParameters()


def _leaflets(plant, leaf):
    first, last = leaf.leaflets
    return np.concatenate([plant.leaflets.centers[first:last], plant.leaflets.half_length[first:last, None]], axis=1)


@pytest.mark.parametrize("kind, seed", [("tomato", 3), ("cherry", 11)])
def test_a_week_later_the_grown_leaves_stand_where_they_stood(kind, seed):
    before, after = grown_plant(kind, seed, 35.0), grown_plant(kind, seed, 42.0)
    settled = GROWTH.internode_days + GROWTH.leaf_days  # its internode and its blade have stopped growing
    old = [k for k in range(len(before.stem.leaves)) if 35.0 - k * GROWTH.plastochron_days >= settled]
    assert len(old) >= 5
    for k in old:
        assert after.stem.leaves[k].height == pytest.approx(before.stem.leaves[k].height, abs=1e-12)
        np.testing.assert_allclose(_leaflets(after, after.stem.leaves[k]), _leaflets(before, before.stem.leaves[k]),
                                   atol=1e-4)  # the stem's polyline is sampled at other heights: 0.1 mm


def test_growth_between_two_visits_a_week_apart():
    before, after = (structure_truth(grown_plant("tomato", 5, age)) for age in (30.0, 37.0))
    new_leaves = after["leaf_count"] - before["leaf_count"]
    assert new_leaves == pytest.approx(7.0 / GROWTH.plastochron_days, abs=1.0)
    head_growth = after["head_z"] - before["head_z"]
    assert new_leaves * GROWTH.internode[0] * 0.5 < head_growth < (new_leaves + 1) * GROWTH.internode[1]
    assert after["leaf_area"] > before["leaf_area"]


def test_fruit_swell_ripen_in_order_and_are_picked():
    ages = np.arange(20.0, 130.0, 5.0)
    seen: dict = {}
    for age in ages:
        for fruit in plant_truth(grown_plant("tomato", 2, float(age)))["fruit"]:
            seen.setdefault(fruit["key"], []).append((age, fruit["equatorial_diameter"], RIPENESS.index(fruit["ripeness"])))
    assert len(seen) >= 8
    picked = 0
    for key, history in seen.items():
        diameters, stages = np.array([h[1] for h in history]), np.array([h[2] for h in history])
        assert np.all(np.diff(diameters) >= -1e-12), key  # never shrinks
        assert np.all(np.diff(stages) <= 0), key  # green (2) -> orange (1) -> red (0), never back
        picked += history[-1][0] < ages[-1]
    assert picked >= 3  # older trusses are harvested before the last visit


def test_an_age_gives_one_plant():
    first, again = grown_plant("tomato", 7, 40.0), grown_plant("tomato", 7, 40.0)
    np.testing.assert_array_equal(first.leaflets.centers, again.leaflets.centers)
    np.testing.assert_array_equal(first.fruit.radii, again.fruit.radii)
    other = grown_plant("tomato", 8, 40.0).leaflets.centers
    assert other.shape != first.leaflets.centers.shape or not np.allclose(other, first.leaflets.centers)


def test_smoothstep_is_flat_at_both_ends_and_clipped():
    x = np.array([-1.0, 0.0, 0.5, 1.0, 2.0])
    np.testing.assert_allclose(smoothstep(x), [0.0, 0.0, 0.5, 1.0, 1.0])
    with pytest.raises(ValueError):
        grown_plant("tomato", 0, -1.0)


def test_a_grown_scene_writes_its_age_and_the_fruit_names_and_refuses_two_heights(tmp_path):
    make_scene(tmp_path / "visit", views=4, res=32, seed=3, supersample=1, gt_points=500, age_days=42.0)
    truth = json.loads((tmp_path / "visit" / "traits_truth.json").read_text())
    assert truth["age_days"] == 42.0 and json.loads((tmp_path / "visit" / "scene.json").read_text())["age_days"] == 42.0
    assert truth["fruit"] and all(f["key"].startswith("t") for f in truth["fruit"])
    assert truth["structure"]["leaf_count"] == int(42.0 // GROWTH.plastochron_days) + 1
    with pytest.raises(InputError, match="--age"):
        make_scene(tmp_path / "both", views=4, res=32, age_days=42.0, stem_top=1.0)
