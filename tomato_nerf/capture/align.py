"""Compare recovered camera poses with true ones after a similarity alignment.

SfM poses are known only up to a similarity (scale, rotation, translation); Umeyama (1991),
"Least-squares estimation of transformation parameters between two point patterns", gives the
s, R, t minimising sum ||dst - (s R src + t)||^2 in closed form from the SVD of the
cross-covariance of the centred point sets.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Tuple

import numpy as np
from jaxtyping import Float


def umeyama(
    source: Float[np.ndarray, "n 3"], target: Float[np.ndarray, "n 3"]
) -> Tuple[float, Float[np.ndarray, "3 3"], Float[np.ndarray, "3"]]:
    """(s, R, t) with target ~= s * R @ source + t (least squares, R a proper rotation)."""
    source = np.asarray(source, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    mean_source, mean_target = source.mean(0), target.mean(0)
    centred_source, centred_target = source - mean_source, target - mean_target
    covariance = centred_target.T @ centred_source / len(source)
    u, singular, vt = np.linalg.svd(covariance)
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1.0
    rotation = u @ sign @ vt
    variance_source = (centred_source**2).sum() / len(source)
    scale = float(np.trace(np.diag(singular) @ sign) / variance_source)
    translation = mean_target - scale * rotation @ mean_source
    return scale, rotation, translation


@dataclass
class PoseErrors:
    """Per-view errors of aligned camera-to-world poses."""

    rotation_deg: Float[np.ndarray, "n"]
    position: Float[np.ndarray, "n"]
    """Camera-centre distance after alignment, in the units of the true poses."""
    scale: float


def rotation_angle_deg(rotation: Float[np.ndarray, "*b 3 3"]) -> Float[np.ndarray, "*b"]:
    """Angle of a rotation matrix: arccos((trace R - 1) / 2), in degrees."""
    cosine = (np.trace(rotation, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)))


def aligned_pose_errors(
    estimated_c2w: Float[np.ndarray, "n 4 4"], true_c2w: Float[np.ndarray, "n 4 4"]
) -> PoseErrors:
    """Align the estimated camera centres to the true ones (Umeyama), then per-view errors.

    Both inputs use the same camera-axis convention (e.g. OpenGL); rotations are compared as
    R_true^T (R_align R_est), so a constant world rotation does not count as error.
    """
    estimated_c2w = np.asarray(estimated_c2w, dtype=np.float64)
    true_c2w = np.asarray(true_c2w, dtype=np.float64)
    scale, rotation, translation = umeyama(estimated_c2w[:, :3, 3], true_c2w[:, :3, 3])
    centres = scale * estimated_c2w[:, :3, 3] @ rotation.T + translation
    rotations = rotation @ estimated_c2w[:, :3, :3]
    relative = np.swapaxes(true_c2w[:, :3, :3], -1, -2) @ rotations
    return PoseErrors(
        rotation_deg=rotation_angle_deg(relative),
        position=np.linalg.norm(centres - true_c2w[:, :3, 3], axis=-1),
        scale=scale,
    )
