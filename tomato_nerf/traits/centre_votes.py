"""Where fruit of a known size may sit: sphere centres voted by the cloud's normals (a Hough transform).

A point ``p`` with unit normal ``n`` on a sphere of radius ``r`` has its centre at ``p - r n`` (outward normal;
the model's normals may point either way, so ``p + r n`` votes too). Every point votes at the radii
``radius * RADIUS_STEPS``; votes are counted in cubic cells of ``CELL_OF_RADIUS * radius``, and a cell that holds
at least ``min_votes`` and no fewer than any of its 26 neighbours is a peak, its centre the mean of its votes.
A leaf's normals are parallel and spread their votes over a sheet; a fruit's meet in one cell.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

RADIUS_STEPS = (0.8, 0.9, 1.0, 1.1, 1.2)
CELL_OF_RADIUS = 0.5


def vote_centres(
    points: Float[np.ndarray, "n 3"], normals: Float[np.ndarray, "n 3"], radius: float, min_votes: int
) -> list[tuple[Float[np.ndarray, " 3"], int]]:
    """Peaks of the centre votes, most votes first: (centre, votes)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    normals = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    usable = np.isfinite(length[:, 0]) & (length[:, 0] > 1e-6) & np.isfinite(points).all(axis=1)
    if radius <= 0 or not usable.any():
        return []
    points, unit = points[usable], normals[usable] / length[usable]
    offsets = np.array([sign * step for sign in (1.0, -1.0) for step in RADIUS_STEPS]) * radius
    votes = (points[None] - offsets[:, None, None] * unit[None]).reshape(-1, 3)
    cell = CELL_OF_RADIUS * radius
    keys = np.floor(votes / cell).astype(np.int64)
    cells, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    strong = np.flatnonzero(counts >= min_votes)
    if not len(strong):
        return []
    lookup = {tuple(cells[k]): counts[k] for k in strong}
    neighbourhood = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) != (0, 0, 0)])
    sums = np.zeros((len(cells), 3))
    np.add.at(sums, inverse, votes)
    peaks = []
    for k in strong:
        around = cells[k] + neighbourhood
        if all(lookup.get(tuple(other), 0) <= counts[k] for other in around):
            peaks.append((sums[k] / counts[k], int(counts[k])))
    peaks.sort(key=lambda peak: -peak[1])
    return peaks
