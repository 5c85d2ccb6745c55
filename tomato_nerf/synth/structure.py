"""The plant's structure as the generator builds it: the main stem's axis, its leaf and truss nodes (metres, z up).

:func:`tomato_nerf.synth.plant.build_plant` fills it; :func:`tomato_nerf.synth.truth.structure_truth` writes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class LeafNode:
    """A compound leaf where it leaves the main stem."""

    height: float
    """z of its node on the stem (m above the pot base)."""
    length: float
    """Node to the terminal leaflet's tip, along the rachis (m): a grower's leaf length."""
    leaflets: tuple[int, int]
    """Its leaflets' index range [first, last) in :attr:`Plant.leaflets`."""


@dataclass
class TrussNode:
    """A fruit truss where it leaves the main stem."""

    height: float
    """z of its node on the stem (m)."""
    fruit: int
    """Fruit it carries (0: a truss that set none)."""


@dataclass
class StemStructure:
    """The main stem as rendered: a polyline of capsules from the soil to the head, with its leaf and truss nodes."""

    centreline: np.ndarray
    """(k, 3) polyline of the capsules' axes, soil to head (m)."""
    radii: np.ndarray
    """(k - 1,) capsule radius of each segment (m)."""
    leaves: list[LeafNode] = field(default_factory=list)
    """Lowest first."""
    trusses: list[TrussNode] = field(default_factory=list)
    """Lowest first."""

    def length_to(self, z: float) -> float:
        """Arc length of the centreline from the soil up to height ``z`` (the polyline rises monotonically)."""
        steps = np.linalg.norm(np.diff(self.centreline, axis=0), axis=1)
        arc = np.concatenate([[0.0], np.cumsum(steps)])
        return float(np.interp(z, self.centreline[:, 2], arc))

    def diameter_at(self, z: float) -> float:
        """Diameter of the segment holding height ``z`` (m)."""
        index = int(np.clip(np.searchsorted(self.centreline[:, 2], z) - 1, 0, len(self.radii) - 1))
        return 2.0 * float(self.radii[index])
