"""Fit a spheroid with a vertical polar axis (a hanging fruit) to points on part of its surface.

Model: ``((x - cx)^2 + (y - cy)^2) / a^2 + (z - cz)^2 / c^2 = 1`` (equatorial radius a, polar radius c).
Linear start: ``A (x^2 + y^2) + B z^2 + C x + D y + E z = 1`` by least squares (exact for noise-free points,
and it needs no full coverage: the calyx cap of a fruit is missing from its colour segment); then
scipy's ``least_squares`` with a soft-L1 loss on the radial residual ``a (rho - 1)``, ``rho`` the point's
normalised radius, so a few stray points do not pull the fit. :func:`fit_sphere` is the same with ``c = a``: on a
fruit seen only in part (its middle between leaves) the aspect is ill-determined and the spheroid can run off to a
needle, while the sphere's four parameters stay fixed by the part's curvature.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from jaxtyping import Float

from tomato_nerf.traits.options import SpheroidFitOptions


@dataclass(frozen=True)
class Spheroid:
    centre: Float[np.ndarray, " 3"]
    equatorial_radius: float
    polar_radius: float
    rms: float
    """Root mean square of the radial residual ``a (rho - 1)`` (same unit as the radii)."""

    @property
    def volume(self) -> float:
        return 4.0 / 3.0 * math.pi * self.equatorial_radius**2 * self.polar_radius

    @property
    def mean_radius(self) -> float:
        return (self.equatorial_radius**2 * self.polar_radius) ** (1.0 / 3.0)


def _conditioned(points: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """(origin, scale, (points - origin) / scale): centred on their mean, the farthest at distance 1, so a fit is the
    same in any unit."""
    origin = points.mean(axis=0)
    scale = float(np.linalg.norm(points - origin, axis=1).max()) or 1.0
    return origin, scale, (points - origin) / scale


def _linear_start(points: np.ndarray) -> np.ndarray | None:
    """(cx, cy, cz, a, c) from the algebraic fit, or None when it is not an ellipsoid."""
    x, y, z = points.T
    design = np.stack([x * x + y * y, z * z, x, y, z], axis=1)
    coef, *_ = np.linalg.lstsq(design, np.ones(len(points)), rcond=None)
    big_a, big_b, c1, d1, e1 = coef
    if big_a <= 0 or big_b <= 0:
        return None
    cx, cy, cz = -c1 / (2 * big_a), -d1 / (2 * big_a), -e1 / (2 * big_b)
    g = 1.0 + big_a * (cx * cx + cy * cy) + big_b * cz * cz
    if g <= 0:
        return None
    return np.array([cx, cy, cz, math.sqrt(g / big_a), math.sqrt(g / big_b)])


def _residual(params: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``a (rho - 1)`` for ``params = (cx, cy, cz, log a, log c)`` (log radii: positive without bounds)."""
    cx, cy, cz = params[:3]
    a, c = np.exp(params[3:])
    rho = np.sqrt(((points[:, 0] - cx) ** 2 + (points[:, 1] - cy) ** 2) / a**2 + (points[:, 2] - cz) ** 2 / c**2)
    return a * (rho - 1.0)


def _jacobian(params: np.ndarray, points: np.ndarray) -> np.ndarray:
    cx, cy, cz = params[:3]
    a, c = np.exp(params[3:])
    dx, dy, dz = points[:, 0] - cx, points[:, 1] - cy, points[:, 2] - cz
    rho = np.maximum(np.sqrt((dx * dx + dy * dy) / a**2 + dz * dz / c**2), 1e-12)
    jac = np.empty((len(points), 5))
    jac[:, 0] = -dx / (a * rho)
    jac[:, 1] = -dy / (a * rho)
    jac[:, 2] = -a * dz / (c * c * rho)
    jac[:, 3] = a * (rho - 1.0) - (dx * dx + dy * dy) / (a * rho)  # d/d(log a)
    jac[:, 4] = -a * dz * dz / (c * c * rho)  # d/d(log c)
    return jac


def fit_spheroid(points: Float[np.ndarray, "n 3"], robust: bool = True,
                 options: SpheroidFitOptions = SpheroidFitOptions()) -> Spheroid | None:
    """Best spheroid through ``points`` (at least 10), or None when no spheroid fits them.

    ``robust=False`` stops at the algebraic fit (cheap: for screening clusters); the robust refinement uses at
    most ``options.max_points`` of the points (an even subsample).
    """
    from scipy.optimize import least_squares

    points = np.asarray(points, dtype=np.float64)
    if len(points) < 10:
        return None
    origin, scale, local = _conditioned(points)
    start = _linear_start(local)
    if start is None or not np.all(np.isfinite(start)) or max(start[3], start[4]) > options.max_start_radius:
        return None  # no ellipsoid through them (a flat patch, a line)
    params = np.concatenate([start[:3], np.log(start[3:])])
    if robust:
        sample = local[:: max(1, len(local) // options.max_points)]
        params = least_squares(
            _residual, params, jac=_jacobian, args=(sample,), loss="soft_l1", f_scale=options.loss_scale,
            max_nfev=options.max_evaluations,
        ).x
    a, c = np.exp(params[3:])
    rms = float(np.sqrt(np.mean(_residual(params, local) ** 2)))
    return Spheroid(origin + scale * params[:3], float(a * scale), float(c * scale), rms * scale)


def _tied(params: np.ndarray) -> np.ndarray:
    """(cx, cy, cz, log r) -> the spheroid's (cx, cy, cz, log a, log c) with a = c = r."""
    return np.concatenate([params, params[3:]])


def _sphere_residual(params: np.ndarray, points: np.ndarray) -> np.ndarray:
    return _residual(_tied(params), points)


def _sphere_jacobian(params: np.ndarray, points: np.ndarray) -> np.ndarray:
    jac = _jacobian(_tied(params), points)
    return np.concatenate([jac[:, :3], jac[:, 3:4] + jac[:, 4:5]], axis=1)


def fit_sphere(points: Float[np.ndarray, "n 3"], options: SpheroidFitOptions = SpheroidFitOptions()) -> Spheroid | None:
    """Best sphere through ``points`` (at least 10) as a :class:`Spheroid` with ``c = a``, or None.

    Linear start ``A |x|^2 + C x + D y + E z = 1``; then soft-L1 least squares on the radial residual ``|x - c| - r``
    (:func:`_residual` with both log radii tied)."""
    from scipy.optimize import least_squares

    points = np.asarray(points, dtype=np.float64)
    if len(points) < 10:
        return None
    origin, scale, local = _conditioned(points)
    design = np.concatenate([np.sum(local * local, axis=1, keepdims=True), local], axis=1)
    coef, *_ = np.linalg.lstsq(design, np.ones(len(local)), rcond=None)
    if coef[0] <= 0:
        return None
    centre = -coef[1:] / (2 * coef[0])
    squared = (1.0 + coef[0] * float(centre @ centre)) / coef[0]
    if squared <= 0 or squared > options.max_start_radius**2:
        return None
    sample = local[:: max(1, len(local) // options.max_points)]
    params = least_squares(
        _sphere_residual, np.concatenate([centre, [0.5 * math.log(squared)]]), jac=_sphere_jacobian,
        args=(sample,), loss="soft_l1", f_scale=options.loss_scale, max_nfev=options.max_evaluations,
    ).x
    radius = float(np.exp(params[3]))
    rms = float(np.sqrt(np.mean(_sphere_residual(params, local) ** 2)))
    return Spheroid(origin + scale * params[:3], radius * scale, radius * scale, rms * scale)
