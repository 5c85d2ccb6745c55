"""The fruit matching of `score_traits`: as many pairs within the true radius as exist, then the closest."""

from __future__ import annotations

from itertools import permutations

import numpy as np
import pytest

from tomato_nerf.traits.scoring import score_traits


def _traits(centres_m) -> dict:
    fruit = [{"centre_in_cloud": list(c), "equatorial_diameter_mm": 20.0, "polar_diameter_mm": 20.0,
              "usda_stage": "red"} for c in centres_m]
    return {"units": {"metric": True, "metric_scale": {"metres_per_unit": 1.0}}, "fruit": fruit,
            "plant": {"height_m": 1.0}}


def _truth(centres_m, radius_m) -> dict:
    fruit = [{"centre": list(c), "equatorial_diameter": 2 * r, "polar_diameter": 2 * r, "usda_stage": "red"}
             for c, r in zip(centres_m, radius_m)]
    return {"fruit": fruit, "plant_height": 1.0}


def test_a_far_false_fruit_does_not_take_a_true_fruits_partner():
    # true A at 0, B at 3 (radius 1); found x at 0.5 (A's), y at -10 (nobody's). On the raw distance the cheaper
    # total is B-x (2.5) + A-y (10) = 12.5 < A-x + B-y = 13.5, which matches nothing.
    score = score_traits(_traits([(0.5, 0, 0), (-10, 0, 0)]), _truth([(0, 0, 0), (3, 0, 0)], [1.0, 1.0]))
    assert score["matched"] == 1 and score["pairs"] == [(0, 0)]
    assert score["precision"] == pytest.approx(0.5) and score["recall"] == pytest.approx(0.5)


def test_the_matching_is_the_largest_set_of_pairs_within_radius():
    """Against brute force over every one-to-one assignment of small random crowds (truss-like clusters)."""
    generator = np.random.default_rng(4)
    for _ in range(60):
        n_true, n_found = generator.integers(1, 6, size=2)
        true = generator.normal(0, 0.03, (n_true, 3))
        radius = generator.uniform(0.008, 0.02, n_true)
        found = np.concatenate([true[generator.integers(0, n_true, n_found)] + generator.normal(0, 0.012, (n_found, 3)),
                                generator.normal(0, 0.3, (1, 3))])  # and one far false fruit
        distance = np.linalg.norm(true[:, None] - found[None], axis=-1)
        size = max(distance.shape)  # square, the missing rows / columns never within radius
        within = np.zeros((size, size), dtype=bool)
        within[:n_true, :len(found)] = distance <= radius[:, None]
        best = max(int(within[np.arange(size), list(chosen)].sum()) for chosen in permutations(range(size)))
        score = score_traits(_traits(found), _truth(true, radius))
        assert score["matched"] == best
        assert all(distance[i, j] <= radius[i] for i, j in score["pairs"])


def test_a_cloud_in_another_frame_is_matched_through_cloud_to_truth_and_keeps_its_own_sizes():
    """Fruit found in a processed frame (rotated, offset, units 2x the truth's) match only through the similarity;
    the diameters and the height stay the traits' own (a similarity's scale must not correct them)."""
    true = np.array([(0.0, 0.0, 0.3), (0.1, 0.0, 0.5)])
    angle = np.radians(30)
    rotation = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    to_truth = np.eye(4)
    to_truth[:3, :3], to_truth[:3, 3] = 0.5 * rotation, (1.0, -2.0, 0.25)
    in_cloud = ((true - to_truth[:3, 3]) @ rotation) / 0.5  # p_truth = 0.5 R p_cloud + t
    traits = _traits(in_cloud)
    traits["plant"]["height_m"] = 1.1
    truth = _truth(true, [0.01, 0.01])
    assert score_traits(traits, truth)["matched"] == 0  # positions read as truth-frame metres: nowhere near
    score = score_traits(traits, truth, cloud_to_truth=to_truth.tolist())
    assert score["matched"] == 2 and score["pairs"] == [(0, 0), (1, 1)]
    assert score["median_equatorial_diameter_error"] == pytest.approx(0.0) and score["height_error"] == pytest.approx(0.1)
