"""A fruit's size from the trained density, not from where the exported rays stopped.

An exported point lies where its camera ray's accumulated weight reached ns-export's fraction, so its depth
depends on the angle the ray met the fruit at, and a fruit has points only where some camera's rays stopped on it.
The field answers for every direction alike. Along each radial line ``c + r u`` (``u`` one of ``directions`` unit
vectors, ``r`` from ``start`` down to ``end`` times the current spheroid's radius ``r0(u)`` in that direction) the
optical depth is integrated inwards,

    C(r) = int_r^{start r0} sigma(c + s u) ds        (trapezoids over ``steps`` samples)

and the skin is where ``C`` reaches ``c* = -log1p(-surface_fraction)``: where a ray coming straight at the fruit
has lost that share of its light. Directions where ``C`` passes ``c*`` within the first samples (a leaf or a
neighbouring fruit lies there) or never does are dropped; the spheroid is fitted again to the skin points
(:func:`~tomato_nerf.traits.spheroid.fit_spheroid`, robust), ``rounds`` times. The tuned values:
:class:`~tomato_nerf.traits.options.FieldProbeOptions`.
"""

from __future__ import annotations

import math
from typing import Callable, Optional

import numpy as np
from jaxtyping import Float

from tomato_nerf.traits.options import FieldProbeOptions, SpheroidFitOptions, fmt_number, fmt_share
from tomato_nerf.traits.spheroid import Spheroid, fit_spheroid

Density = Callable[[Float[np.ndarray, "n 3"]], Float[np.ndarray, " n"]]
"""sigma at points of the plant frame, per unit length of that frame."""


def fibonacci_directions(count: int) -> Float[np.ndarray, "count 3"]:
    """Nearly uniform unit vectors on the sphere (golden-angle spiral)."""
    k = np.arange(count) + 0.5
    polar = np.arccos(1.0 - 2.0 * k / count)
    azimuth = math.pi * (1.0 + math.sqrt(5.0)) * k
    return np.stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)], axis=1)


def skin_points(density: Density, spheroid: Spheroid, options: FieldProbeOptions = FieldProbeOptions()
                ) -> tuple[Float[np.ndarray, "m 3"], float]:
    """The skin point along every free radial line around ``spheroid``, and the share of lines that were free."""
    target = -math.log1p(-options.surface_fraction)
    directions = options.directions
    units = fibonacci_directions(directions)
    a, c = spheroid.equatorial_radius, spheroid.polar_radius
    radius = 1.0 / np.sqrt((units[:, 0] ** 2 + units[:, 1] ** 2) / a**2 + units[:, 2] ** 2 / c**2)
    radii = radius[:, None] * np.linspace(options.start, options.end, options.steps)[None, :]  # decreasing inwards
    samples = spheroid.centre + units[:, None, :] * radii[..., None]
    sigma = np.asarray(density(samples.reshape(-1, 3)), dtype=np.float64).reshape(radii.shape)
    sigma = np.nan_to_num(np.maximum(sigma, 0.0), nan=0.0, posinf=1e10)
    steps = radii[:, :-1] - radii[:, 1:]
    optical = np.concatenate([np.zeros((directions, 1)), np.cumsum(0.5 * (sigma[:, 1:] + sigma[:, :-1]) * steps, axis=1)], axis=1)
    reached = optical >= target
    first = np.where(reached.any(axis=1), reached.argmax(axis=1), 0)
    free = first > options.blocked_steps  # 0: never reached, or blocked at the start of the line
    rows = np.flatnonzero(free)
    j = first[rows]
    before, after = optical[rows, j - 1], optical[rows, j]
    share = (target - before) / np.maximum(after - before, 1e-12)
    skin = radii[rows, j - 1] + share * (radii[rows, j] - radii[rows, j - 1])
    return spheroid.centre + units[rows] * skin[:, None], float(free.mean())


def refine_spheroid(density: Density, spheroid: Spheroid, options: FieldProbeOptions = FieldProbeOptions(),
                    fitting: SpheroidFitOptions = SpheroidFitOptions()) -> tuple[Optional[Spheroid], str]:
    """``spheroid`` fitted again to the field's skin points (``options.rounds`` times) and 'field', or None and why
    the field gave no fruit there: 'hidden' (too few free directions), 'no fit', or 'moved' (a change beyond
    ``options.max_change``)."""
    o = options
    current = spheroid
    for _ in range(o.rounds):
        points, free = skin_points(density, current, o)
        if free < o.min_free_share or len(points) < o.min_skin_points:
            return None, "hidden"
        fitted = fit_spheroid(points, options=fitting)
        if fitted is None:
            return None, "no fit"
        current = fitted
    radius = spheroid.equatorial_radius
    moved = float(np.linalg.norm(current.centre - spheroid.centre))
    if (abs(current.equatorial_radius / radius - 1.0) > o.max_change
            or abs(current.polar_radius / spheroid.polar_radius - 1.0) > o.max_change or moved > o.max_change * radius):
        return None, "moved"
    return current, "field"


def field_method(options: FieldProbeOptions) -> str:
    """How ``options`` size a fruit on the field, for traits.json."""
    o, n, share = options, fmt_number, fmt_share
    return (
        f"with a trained run, refitted to the skin the field gives along {o.directions} radial lines (where a head-on "
        f"ray has lost {share(o.surface_fraction)} of its light; {o.steps} samples from {n(o.start)} to {n(o.end)} "
        f"of the radius, {o.rounds} rounds; the cloud's fit kept when under {share(o.min_free_share)} of the lines "
        f"are free or the fit moves by over {share(o.max_change)}; size_from 'field')"
    )
