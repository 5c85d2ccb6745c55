"""Which truss a fruit hangs on: fruit of one truss hang close together, trusses lie apart up the stem.

Single-linkage clustering (scipy) of the fruit centres, cut at ``link_diameters`` x the median fruit diameter
(:class:`~tomato_nerf.traits.options.TrussOptions`): two fruit share a truss when a chain of fruit, each within
that distance of the next, joins them. Trusses are numbered from the lowest (0) up, by their mean height.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

from tomato_nerf.traits.options import TrussOptions, fmt_number


def assign_trusses(centres: Float[np.ndarray, "n 3"], diameters: Float[np.ndarray, " n"],
                   options: TrussOptions = TrussOptions()) -> np.ndarray:
    """Truss number of each fruit (0 = lowest truss)."""
    from scipy.cluster.hierarchy import fcluster, linkage

    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    if len(centres) == 0:
        return np.zeros(0, dtype=int)
    if len(centres) == 1:
        return np.zeros(1, dtype=int)
    cut = options.link_diameters * float(np.median(diameters))
    labels = fcluster(linkage(centres, method="single"), cut, "distance")
    order = sorted(set(labels), key=lambda label: centres[labels == label, 2].mean())
    return np.array([order.index(label) for label in labels], dtype=int)


def truss_method(options: TrussOptions) -> str:
    """How ``options`` group fruit into trusses, for traits.json."""
    return (
        f"single-linkage clustering of fruit centres (scipy), cut at {fmt_number(options.link_diameters)} x the median "
        "fruit diameter; numbered from the lowest truss (0) up; an estimate: trusses that hang close together merge"
    )
