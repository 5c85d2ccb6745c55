"""Clean a cloud before comparing: statistical outlier removal (as in CloudCompare's SOR) and a crop box."""

from __future__ import annotations

from typing import Optional, Sequence, Tuple

import numpy as np
from jaxtyping import Bool, Float

from tomato_nerf.errors import InputError


def statistical_outlier_mask(points: Float[np.ndarray, "n 3"], neighbors: int = 50, std_ratio: float = 2.0) -> Bool[np.ndarray, " n"]:
    """Points to keep after SOR (open3d ``remove_statistical_outlier``).

    For each point, d = mean distance to its ``neighbors`` nearest neighbours; a point is kept when
    d <= mean(d) + std_ratio * std(d) over the cloud (CloudCompare's SOR uses the same rule).
    ``neighbors <= 0`` disables the filter; a cloud with too few points for it is returned unfiltered.
    """
    n = len(points)
    keep = np.ones(n, dtype=bool)
    if neighbors <= 0 or n <= neighbors:
        return keep
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    _, kept_indices = cloud.remove_statistical_outlier(nb_neighbors=int(neighbors), std_ratio=float(std_ratio))
    keep[:] = False
    keep[np.asarray(kept_indices, dtype=np.int64)] = True
    return keep


def crop_box_mask(
    points: Float[np.ndarray, "n 3"],
    crop_min: Optional[Sequence[float]],
    crop_max: Optional[Sequence[float]],
) -> Bool[np.ndarray, " n"]:
    """Points inside the axis-aligned box ``crop_min <= p <= crop_max`` (a missing bound is unbounded)."""
    lower, upper = check_crop_box(crop_min, crop_max)
    return np.all((points >= lower) & (points <= upper), axis=1)


def check_crop_box(
    crop_min: Optional[Sequence[float]], crop_max: Optional[Sequence[float]]
) -> Tuple[np.ndarray, np.ndarray]:
    """The box as two length-3 arrays (``-inf``/``inf`` where not given); InputError if it is empty."""
    lower = np.full(3, -np.inf) if crop_min is None else np.asarray(crop_min, dtype=np.float64)
    upper = np.full(3, np.inf) if crop_max is None else np.asarray(crop_max, dtype=np.float64)
    if lower.shape != (3,) or upper.shape != (3,):
        raise InputError("--crop-min and --crop-max each take three numbers (x y z)")
    if np.any(lower >= upper):
        raise InputError(f"crop box is empty: crop-min {lower.tolist()} is not below crop-max {upper.tolist()}")
    return lower, upper
