"""Register the predicted cloud onto the reference: none, rigid ICP, or similarity ICP (with scale).

Coarse start: the identity, and centroid + principal axes (PCA). The principal axes are known only up to
sign, so the four proper (det = +1) sign flips are all tried; for ``icp-scale`` the PCA start also scales by
sqrt(trace Cov_ref / trace Cov_pred) (ratio of RMS radii). Each start is refined by point-to-point ICP
(open3d, Besl & McKay 1992; with scale: Umeyama 1991) at shrinking correspondence distances, on a
subsample; the start with the best symmetric inlier score (:class:`_OverlapScore`) is refined further.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Literal, Optional, Sequence, Tuple

import numpy as np
from jaxtyping import Float
from scipy.spatial import cKDTree

from tomato_nerf.errors import InputError

AlignMethod = Literal["none", "icp", "icp-scale"]

#: ICP correspondence distances, as fractions of the reference's bounding-box diagonal (coarse to fine).
ICP_SCHEDULE = (0.10, 0.04, 0.015)
#: A start whose symmetric inlier score reaches this ends the search.
EARLY_ACCEPT_SCORE = 0.995
_PROPER_SIGN_FLIPS = ((1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1))


@dataclass
class AlignmentResult:
    """``transform`` maps prediction coordinates (as given to :func:`align`) into the reference frame:
    x_ref = transform[:3, :3] @ x + transform[:3, 3], with transform[:3, :3] = scale * rotation."""

    method: str
    transform: Float[np.ndarray, "4 4"] = field(default_factory=lambda: np.eye(4))
    start: str = "identity"
    icp_inlier_rmse: Optional[float] = None
    """open3d's RMSE of the final ICP's correspondences (None without ICP)."""
    icp_fitness: Optional[float] = None
    """open3d's fitness of the final ICP: share of source points with a correspondence (None without ICP)."""

    @property
    def scale(self) -> float:
        return float(np.cbrt(np.linalg.det(self.transform[:3, :3])))

    @property
    def rotation(self) -> Float[np.ndarray, "3 3"]:
        return self.transform[:3, :3] / self.scale

    def apply(self, points: Float[np.ndarray, "n 3"]) -> Float[np.ndarray, "n 3"]:
        return points @ self.transform[:3, :3].T + self.transform[:3, 3]

    def to_dict(self) -> Dict[str, object]:
        return {
            "method": self.method,
            "start": self.start,
            "transform": self.transform.tolist(),
            "scale": self.scale,
            "rotation_angle_deg": rotation_angle_deg(self.rotation),
            "translation": self.transform[:3, 3].tolist(),
            "icp_fitness": self.icp_fitness,
            "icp_inlier_rmse": self.icp_inlier_rmse,
        }


def rotation_angle_deg(rotation: Float[np.ndarray, "3 3"]) -> float:
    """Angle of a rotation matrix, from trace(R) = 1 + 2 cos(theta)."""
    cos_theta = np.clip((np.trace(rotation) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(cos_theta)))


def _principal_axes(points: np.ndarray) -> Tuple[np.ndarray, np.ndarray, float]:
    """Centroid, eigenvectors of the covariance (columns, largest variance first, det +1), trace."""
    centroid = points.mean(axis=0)
    covariance = np.cov((points - centroid).T)
    eigenvalues, eigenvectors = np.linalg.eigh(covariance)
    axes = eigenvectors[:, ::-1].copy()
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1.0
    return centroid, axes, float(eigenvalues.sum())


def _similarity(rotation: np.ndarray, scale: float, source_centre: np.ndarray, target_centre: np.ndarray) -> np.ndarray:
    """4x4 map x -> scale * R (x - source_centre) + target_centre."""
    transform = np.eye(4)
    transform[:3, :3] = scale * rotation
    transform[:3, 3] = target_centre - scale * rotation @ source_centre
    return transform


def coarse_starts(pred: np.ndarray, ref: np.ndarray, with_scaling: bool) -> List[Tuple[str, np.ndarray]]:
    """Candidate initial transforms: identity, centroid (+scale) shift, and the four PCA sign flips."""
    mu_p, axes_p, trace_p = _principal_axes(pred)
    mu_r, axes_r, trace_r = _principal_axes(ref)
    scale = float(np.sqrt(trace_r / trace_p)) if with_scaling and trace_p > 0 else 1.0
    starts = [("identity", np.eye(4)), ("centroid", _similarity(np.eye(3), scale, mu_p, mu_r))]
    for signs in _PROPER_SIGN_FLIPS:
        rotation = axes_r @ np.diag(signs) @ axes_p.T
        starts.append((f"pca{''.join('+' if s > 0 else '-' for s in signs)}", _similarity(rotation, scale, mu_p, mu_r)))
    return starts


def _icp(source, target, init: np.ndarray, distances: Sequence[float], with_scaling: bool, iterations: int):
    import open3d as o3d

    registration = o3d.pipelines.registration
    estimation = registration.TransformationEstimationPointToPoint(with_scaling=with_scaling)
    criteria = registration.ICPConvergenceCriteria(relative_fitness=1e-7, relative_rmse=1e-7, max_iteration=iterations)
    transform, result = init, None
    for distance in distances:
        result = registration.registration_icp(source, target, distance, transform, estimation, criteria)
        transform = np.asarray(result.transformation)
    return transform, result


class _OverlapScore:
    """Symmetric inlier score of a candidate transform: the harmonic mean of the share of (sampled) predicted
    points within ``distance`` of the reference and the share of (sampled) reference points within ``distance``
    of the moved prediction. Symmetric, so a prediction shrunk onto a small part of the reference (a degenerate
    similarity) scores low. The samples are drawn once, so every candidate is judged on the same points."""

    def __init__(self, pred: np.ndarray, ref: np.ndarray, distance: float, count: int, rng: np.random.Generator):
        self.pred, self.distance = pred, distance
        self.pred_index = _sample_index(len(pred), count, rng)
        self.ref_sample = ref[_sample_index(len(ref), count, rng)]
        self.ref_tree = cKDTree(ref)

    def __call__(self, transform: np.ndarray) -> float:
        moved = self.pred @ transform[:3, :3].T + transform[:3, 3]
        pred_share = float(np.mean(self.ref_tree.query(moved[self.pred_index], workers=-1)[0] <= self.distance))
        ref_share = float(np.mean(cKDTree(moved).query(self.ref_sample, workers=-1)[0] <= self.distance))
        total = pred_share + ref_share
        return 0.0 if total == 0 else 2.0 * pred_share * ref_share / total


def _sample_index(n: int, count: int, rng: np.random.Generator) -> np.ndarray:
    return np.arange(n) if n <= count else rng.choice(n, count, replace=False)


def align(
    pred: Float[np.ndarray, "n 3"],
    ref: Float[np.ndarray, "m 3"],
    method: AlignMethod,
    diagonal: float,
    inlier_fraction: float = 0.02,
    max_search_points: int = 3_000,
    max_refine_points: int = 200_000,
    seed: int = 0,
) -> AlignmentResult:
    """Find the transform taking ``pred`` onto ``ref``.

    ``diagonal``: the reference's bounding-box diagonal; starts are ranked by :class:`_OverlapScore` at
    ``inlier_fraction * diagonal`` on subsamples of ``max_search_points`` points; the final refinement uses
    at most ``max_refine_points`` points of each cloud.
    """
    if method == "none":
        return AlignmentResult(method="none")
    if method not in ("icp", "icp-scale"):
        raise ValueError(f"unknown alignment method {method!r}")
    import open3d as o3d

    with_scaling = method == "icp-scale"
    distances = [fraction * diagonal for fraction in ICP_SCHEDULE]

    def cloud(points: np.ndarray):
        return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points, dtype=np.float64)))

    def subsample(points: np.ndarray, count: int) -> np.ndarray:
        return points[_sample_index(len(points), count, rng)]

    rng = np.random.default_rng(seed)
    source, target = cloud(subsample(pred, max_search_points)), cloud(subsample(ref, 4 * max_search_points))
    score = _OverlapScore(pred, ref, inlier_fraction * diagonal, max_search_points, rng)

    best = None
    for name, start in coarse_starts(pred, ref, with_scaling):
        # Rank the starts after the coarse levels only; the finest level is run once, on the winner.
        transform, _ = _icp(source, target, start, distances[:-1], with_scaling, iterations=20)
        if not _usable(transform):
            continue  # ICP with scale can collapse the source onto a point
        value = score(transform)
        if best is None or value > best[0]:
            best = (value, name, transform)
        if value >= EARLY_ACCEPT_SCORE:
            break  # near-complete overlap: no other start can do meaningfully better
    if best is None:
        raise InputError(f"clouds could not be aligned: {method} diverged from every start", fix="try --align icp or a crop box")
    _, name, transform = best

    # Refine the winner at the finest level: on the search samples, then on (up to) max_refine_points.
    result = None
    for source_points, target_points, iterations in (
        (source, target, 50),
        (cloud(subsample(pred, max_refine_points)), cloud(subsample(ref, max_refine_points)), 100),
    ):
        refined, step = _icp(source_points, target_points, transform, distances[-1:], with_scaling, iterations)
        if _usable(refined):
            transform, result = refined, step
    return AlignmentResult(
        method=method,
        transform=transform,
        start=name,
        icp_inlier_rmse=None if result is None else float(result.inlier_rmse),
        icp_fitness=None if result is None else float(result.fitness),
    )


def _usable(transform: np.ndarray) -> bool:
    """Finite, with a scale factor that has not collapsed (or exploded)."""
    if not np.all(np.isfinite(transform)):
        return False
    scale = np.cbrt(np.linalg.det(transform[:3, :3]))
    return bool(1e-6 < scale < 1e6)
