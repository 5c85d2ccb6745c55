"""A fruit's size from the trained density, not from where the exported rays stopped.

An exported point lies where its camera ray's accumulated weight reached ns-export's fraction, so its depth
depends on the angle the ray met the fruit at (tuning cherry, seed 31, fraction 0.25: head-on rays 0.6 mm inside
the true skin, grazing ones 0.6 mm outside), and a fruit has points only where some camera's rays stopped on it:
fits to ~200 points of a 25 mm cherry were 7 % off in the median. The field answers for every direction alike.
Along each radial line ``c + r u`` (``u`` one of ``DIRECTIONS`` unit vectors, ``r`` from ``START`` down to ``END``
times the current spheroid's radius ``r0(u)`` in that direction) the optical depth is integrated inwards,

    C(r) = int_r^{START r0} sigma(c + s u) ds        (trapezoids over ``STEPS`` samples)

and the skin is where ``C`` reaches ``c* = -log1p(-SURFACE_FRACTION)``: where a ray coming straight at the
fruit has lost that share of its light. Directions where ``C`` passes ``c*`` within the first samples (a leaf or a
neighbouring fruit lies there) or never does are dropped; the spheroid is fitted again to the skin points
(:func:`~tomato_nerf.traits.spheroid.fit_spheroid`, robust), twice.
"""

from __future__ import annotations

import math
from typing import Callable, Optional

import numpy as np
from jaxtyping import Float

from tomato_nerf.traits.spheroid import Spheroid, fit_spheroid

Density = Callable[[Float[np.ndarray, "n 3"]], Float[np.ndarray, " n"]]
"""sigma at points of the plant frame, per unit length of that frame."""

SURFACE_FRACTION = 0.12
"""Share of a head-on ray's light lost at the skin. Chosen on the tuning plants (seed 31, 10-minute runs; the tomato's
had 445 steps), median |error| of the equatorial / polar diameter (``python -m benchmarks.fruit_finder --set
field_probe.SURFACE_FRACTION=F``): cherry 0.18: 5.9 / 7.6 %, 0.15: 4.6 / 4.9 %, 0.13: 3.6 / 3.9 %, 0.12: 3.1 / 3.6 %,
0.10: 5.5 / 5.5 % (sizes too large); tomato 0.18: 4.6 / 6.1 %, 0.15: 3.3 / 4.9 %, 0.13: 2.3 / 3.7 %, 0.12: 2.0 /
3.1 %, 0.10: 1.4 / 2.0 %; sized on their clouds (``--cloud-sizes``): cherry 7.1 / 6.8 %, tomato 4.7 / 1.8 %."""
DIRECTIONS = 256
STEPS = 97
START, END = 1.6, 0.4
"""The radial search, as shares of the current radius in each direction."""
MIN_FREE_SHARE = 0.3
"""Fewer free directions than this share: the fruit is too hidden in the field; its cloud fit stays."""
MAX_CHANGE = 0.35
"""A refined radius this much larger or smaller than the cloud's, or a centre moved by more than this share of the
radius: the probe found something else (a neighbour, a leaf); the cloud fit stays."""


def fibonacci_directions(count: int) -> Float[np.ndarray, "count 3"]:
    """Nearly uniform unit vectors on the sphere (golden-angle spiral)."""
    k = np.arange(count) + 0.5
    polar = np.arccos(1.0 - 2.0 * k / count)
    azimuth = math.pi * (1.0 + math.sqrt(5.0)) * k
    return np.stack([np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)], axis=1)


def skin_points(density: Density, spheroid: Spheroid) -> tuple[Float[np.ndarray, "m 3"], float]:
    """The skin point along every free radial line around ``spheroid``, and the share of lines that were free
    (the module's constants are read at each call, so a benchmark can set them)."""
    target = -math.log1p(-SURFACE_FRACTION)
    directions = DIRECTIONS
    units = fibonacci_directions(directions)
    a, c = spheroid.equatorial_radius, spheroid.polar_radius
    radius = 1.0 / np.sqrt((units[:, 0] ** 2 + units[:, 1] ** 2) / a**2 + units[:, 2] ** 2 / c**2)
    radii = radius[:, None] * np.linspace(START, END, STEPS)[None, :]  # decreasing along each line
    samples = spheroid.centre + units[:, None, :] * radii[..., None]
    sigma = np.asarray(density(samples.reshape(-1, 3)), dtype=np.float64).reshape(radii.shape)
    sigma = np.nan_to_num(np.maximum(sigma, 0.0), nan=0.0, posinf=1e10)
    steps = radii[:, :-1] - radii[:, 1:]
    optical = np.concatenate([np.zeros((directions, 1)), np.cumsum(0.5 * (sigma[:, 1:] + sigma[:, :-1]) * steps, axis=1)], axis=1)
    reached = optical >= target
    first = np.where(reached.any(axis=1), reached.argmax(axis=1), 0)
    free = first > 2  # 0: never reached, or blocked at the start of the line
    rows = np.flatnonzero(free)
    j = first[rows]
    before, after = optical[rows, j - 1], optical[rows, j]
    share = (target - before) / np.maximum(after - before, 1e-12)
    skin = radii[rows, j - 1] + share * (radii[rows, j] - radii[rows, j - 1])
    return spheroid.centre + units[rows] * skin[:, None], float(free.mean())


def refine_spheroid(density: Density, spheroid: Spheroid, rounds: int = 2) -> tuple[Optional[Spheroid], str]:
    """``spheroid`` fitted again to the field's skin points (``rounds`` times) and 'field', or None and why the field
    gave no fruit there: 'hidden' (too few free directions), 'no fit', or 'moved' (a change beyond ``MAX_CHANGE``)."""
    current = spheroid
    for _ in range(rounds):
        points, free = skin_points(density, current)
        if free < MIN_FREE_SHARE or len(points) < 20:
            return None, "hidden"
        fitted = fit_spheroid(points)
        if fitted is None:
            return None, "no fit"
        current = fitted
    radius = spheroid.equatorial_radius
    moved = float(np.linalg.norm(current.centre - spheroid.centre))
    if (abs(current.equatorial_radius / radius - 1.0) > MAX_CHANGE
            or abs(current.polar_radius / spheroid.polar_radius - 1.0) > MAX_CHANGE or moved > MAX_CHANGE * radius):
        return None, "moved"
    return current, "field"
