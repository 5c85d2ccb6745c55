"""The paper's "normalized" comparison mode, made exact.

The paper (Sec. 4, CloudCompare) normalizes "both the predicted point cloud and the real point cloud"
without saying how. Here: after alignment, ONE similarity taken from the reference is applied to both
clouds, x -> (x - c) / D, with c the centre and D the diagonal length of the reference's axis-aligned
bounding box. The reference then spans a box of diagonal 1 centred at the origin, and every distance is a
fraction of the reference's size. Normalizing each cloud by its own box would silently absorb a scale
error of the prediction; fitting scale is what ``--align icp-scale`` is for.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict

import numpy as np
from jaxtyping import Float

DEFINITION = (
    "both clouds mapped by x -> (x - c) / D, where c is the centre and D the diagonal length of the "
    "reference's axis-aligned bounding box (after SOR and crop); the same map for both clouds, applied after "
    "alignment, so distances are fractions of the reference's bounding-box diagonal"
)


def bounding_box_diagonal(points: Float[np.ndarray, "n 3"]) -> float:
    """Length of the diagonal of the axis-aligned bounding box."""
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


@dataclass(frozen=True)
class Normalization:
    """x -> (x - centre) / diagonal, from the reference cloud (coordinates in input units)."""

    centre: Float[np.ndarray, " 3"]
    diagonal: float

    @classmethod
    def from_reference(cls, reference: Float[np.ndarray, "n 3"]) -> "Normalization":
        centre = 0.5 * (reference.max(axis=0) + reference.min(axis=0))
        return cls(centre=centre, diagonal=bounding_box_diagonal(reference))

    def apply(self, points: Float[np.ndarray, "n 3"]) -> Float[np.ndarray, "n 3"]:
        return (points - self.centre) / self.diagonal

    def to_dict(self, input_to_mm: float | None) -> Dict[str, object]:
        out: Dict[str, object] = {
            "definition": DEFINITION,
            "centre": [float(v) for v in self.centre],
            "diagonal": self.diagonal,
        }
        if input_to_mm is not None:
            out["diagonal_mm"] = self.diagonal * input_to_mm
        return out
