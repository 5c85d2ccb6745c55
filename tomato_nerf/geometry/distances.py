"""Cloud-to-cloud distance with CloudCompare's C2C semantics: for each point of the compared cloud,
the Euclidean distance to its nearest point in the reference cloud (no local surface model)."""

from __future__ import annotations

import numpy as np
from jaxtyping import Float
from scipy.spatial import cKDTree


def nearest_distances(query: Float[np.ndarray, "n 3"], target: Float[np.ndarray, "m 3"]) -> Float[np.ndarray, " n"]:
    """d_i = min_j ||query_i - target_j||, via a k-d tree on ``target`` (all cores)."""
    tree = cKDTree(np.asarray(target, dtype=np.float64))
    distances, _ = tree.query(np.asarray(query, dtype=np.float64), k=1, workers=-1)
    return np.asarray(distances, dtype=np.float64)
