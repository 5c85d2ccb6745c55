"""Whole-plant traits in the plant frame (z up, ground z = 0): height, canopy width, convex-hull volume."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from jaxtyping import Float

HEIGHT_METHOD = ("highest point above the ground along the up axis, after outlier removal (the ground: the scene's "
                 "ground plane when transforms.json has one, else the cloud's lowest point)")
WIDTH_METHOD = "largest distance between two points of the cloud projected on the ground plane (2D convex hull)"
HULL_METHOD = "volume of the 3D convex hull of the whole cloud, pot included (scipy ConvexHull / qhull)"


@dataclass(frozen=True)
class PlantShape:
    height: float
    canopy_width: float
    width_direction: Float[np.ndarray, " 2"]
    """Unit ground-plane direction of the canopy width."""
    hull_volume: float


def plant_shape(points: Float[np.ndarray, "n 3"]) -> PlantShape:
    """Height ``max z`` (the plant frame's ground is z = 0), canopy width (diameter of the ground projection) and
    convex-hull volume."""
    from scipy.spatial import ConvexHull

    height = float(points[:, 2].max())
    flat = points[:, :2]
    corners = flat[ConvexHull(flat).vertices]
    gaps = np.linalg.norm(corners[:, None, :] - corners[None, :, :], axis=-1)
    i, j = np.unravel_index(np.argmax(gaps), gaps.shape)
    direction = corners[j] - corners[i]
    width = float(np.linalg.norm(direction))
    return PlantShape(height, width, direction / max(width, 1e-12), float(ConvexHull(points).volume))
