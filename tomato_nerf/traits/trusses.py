"""Which truss a fruit hangs on: fruit of one truss hang close together, trusses lie apart up the stem.

Single-linkage clustering (scipy) of the fruit centres, cut at ``LINK_DIAMETERS`` x the median fruit diameter:
two fruit share a truss when a chain of fruit, each within that distance of the next, joins them. Trusses are
numbered from the lowest (0) up, by their mean height.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

LINK_DIAMETERS = 2.0
TRUSS_METHOD = (
    "single-linkage clustering of fruit centres (scipy), cut at 2 x the median fruit diameter; numbered from the "
    "lowest truss (0) up; an estimate: trusses that hang close together merge"
)


def assign_trusses(centres: Float[np.ndarray, "n 3"], diameters: Float[np.ndarray, " n"]) -> np.ndarray:
    """Truss number of each fruit (0 = lowest truss)."""
    from scipy.cluster.hierarchy import fcluster, linkage

    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    if len(centres) == 0:
        return np.zeros(0, dtype=int)
    if len(centres) == 1:
        return np.zeros(1, dtype=int)
    labels = fcluster(linkage(centres, method="single"), LINK_DIAMETERS * float(np.median(diameters)), "distance")
    order = sorted(set(labels), key=lambda label: centres[labels == label, 2].mean())
    return np.array([order.index(label) for label in labels], dtype=int)
