"""Centre votes (tomato_nerf/traits/centre_votes.py) and the fruit finder's voted pass."""

from __future__ import annotations

import numpy as np

from tomato_nerf.traits.centre_votes import CELL_OF_RADIUS, vote_centres


def _sphere(rng, centre, radius, count):
    normals = rng.normal(size=(count, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return np.asarray(centre) + radius * normals, normals


def test_a_sphere_beside_a_leaf_gives_the_strongest_peak_at_its_centre():
    rng = np.random.default_rng(0)
    fruit, fruit_normals = _sphere(rng, [0.1, -0.05, 0.3], 0.012, 400)
    leaf = np.c_[rng.uniform(0.0, 0.08, (1500, 2)), np.full(1500, 0.25)]  # a flat leaf, normals up
    leaf_normals = np.tile([0.0, 0.0, 1.0], (1500, 1))
    flipped = fruit_normals.copy()
    flipped[::3] *= -1  # normals of either sign vote alike
    peaks = vote_centres(np.r_[fruit, leaf], np.r_[flipped, leaf_normals], 0.012, min_votes=15)
    centre, votes = peaks[0]
    assert np.linalg.norm(centre - [0.1, -0.05, 0.3]) < CELL_OF_RADIUS * 0.012
    assert votes > 100
    assert all(np.linalg.norm(c - [0.1, -0.05, 0.3]) < 0.02 or v < votes / 2 for c, v in peaks[1:])


def test_a_wrong_size_or_unusable_normals_give_no_peak():
    rng = np.random.default_rng(1)
    fruit, normals = _sphere(rng, [0, 0, 0], 0.012, 300)
    strongest = vote_centres(fruit, normals, 0.012, min_votes=15)[0][1]
    wrong = vote_centres(fruit, normals, 0.04, min_votes=15)  # a fruit three times smaller than expected
    assert not wrong or wrong[0][1] < strongest / 3
    assert vote_centres(fruit, np.zeros_like(normals), 0.012, min_votes=1) == []
    assert vote_centres(fruit, np.full_like(normals, np.nan), 0.012, min_votes=1) == []
    assert vote_centres(fruit, normals, 0.0, min_votes=1) == []
