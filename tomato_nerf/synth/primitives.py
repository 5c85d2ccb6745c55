"""Analytic surface primitives with exact, vectorised ray intersection and area-uniform sampling.

Every group holds ``n`` primitives of one kind as arrays and offers the same small interface:

* ``bounding_spheres()`` -> centres ``(n, 3)``, radii ``(n,)`` (the renderer culls with them);
* ``intersect(index, origin, directions)`` -> ray parameter ``t`` of the first hit (``inf`` on a miss) of
  ray ``k`` with primitive ``index[k]``: ``(m,)`` ray/primitive pairs, unit ``directions`` ``(m, 3)``, one
  ``origin`` ``(3,)`` for all rays or one per ray ``(m, 3)``;
* ``normals(index, points)`` -> unit normals (outward for solids, the reference side for sheets);
* ``areas()``, ``sample(index, rng)`` -> one point (and its normal) per entry of ``index``, uniform in
  area on primitive ``index[k]``;
* ``inside(i, points)`` (solids only) -> whether points lie strictly inside primitive ``i``;
* ``aabb(i)`` -> the exact axis-aligned bounds of primitive ``i``.

Here the solids (ellipsoids, capsules: ray-quadric intersections, a sphere scaled to an ellipsoid and a
cylinder with spherical caps) and the helpers all groups share; the sheets (``two_sided = True``: leaflets,
pot wall, soil), which have no inside and are seen from both sides, are in :mod:`.sheets`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from jaxtyping import Float

EPS_T = 1e-7  # smallest accepted ray parameter (m)


def row_dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Row-wise dot product of ``(m, 3)`` arrays."""
    return np.einsum("ij,ij->i", x, y)


def _unit_sphere(count: int, rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=(count, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def rejection_sample(draw, accept, count: int) -> np.ndarray:
    """``count`` rows: row ``k`` is redrawn with ``draw(m)`` until ``accept(values, rows)`` holds for it."""
    out = None
    todo = np.arange(count)
    while len(todo):
        values = draw(len(todo))
        if out is None:
            out = np.empty((count,) + values.shape[1:])
        ok = accept(values, todo)
        out[todo[ok]] = values[ok]
        todo = todo[~ok]
    return out if out is not None else np.empty((0, 3))


@dataclass
class Ellipsoids:
    """Axis-aligned ellipsoids ``sum(((x - c) / r)^2) = 1`` (fruit: ``r = (a, a, c)``)."""

    centers: Float[np.ndarray, "n 3"]
    radii: Float[np.ndarray, "n 3"]
    two_sided = False
    solid = True

    @property
    def n(self) -> int:
        return len(self.centers)

    def bounding_spheres(self):
        return self.centers, self.radii.max(axis=1)

    def intersect(self, index, origin, directions):
        """Unit-sphere test after scaling space by ``1 / r``: ``|oc + t dd|^2 = 1``."""
        r = self.radii[index]
        oc = (origin - self.centers[index]) / r
        dd = directions / r
        a = row_dot(dd, dd)
        b = row_dot(oc, dd)
        disc = b * b - a * (row_dot(oc, oc) - 1.0)
        t = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
        return np.where((disc >= 0.0) & (t > EPS_T), t, np.inf)

    def normals(self, index, points):
        g = (points - self.centers[index]) / self.radii[index] ** 2
        return g / np.linalg.norm(g, axis=1, keepdims=True)

    def areas(self):
        """Knud Thomsen's approximation (relative error < 1.1 %); used only to share out samples."""
        p = 1.6075
        a, b, c = (self.radii[:, k] ** p for k in range(3))
        return 4.0 * np.pi * ((a * b + a * c + b * c) / 3.0) ** (1.0 / p)

    def sample(self, index, rng):
        """Map sphere samples onto the ellipsoid, keeping each with probability proportional to its area stretch."""
        r = self.radii[index]
        stretch = np.stack([r[:, 1] * r[:, 2], r[:, 0] * r[:, 2], r[:, 0] * r[:, 1]], axis=1)
        n = rejection_sample(
            lambda k: _unit_sphere(k, rng),
            lambda n, rows: rng.uniform(size=len(rows)) * stretch[rows].max(axis=1) < np.linalg.norm(n * stretch[rows], axis=1),
            len(index),
        )
        points = self.centers[index] + n * r
        return points, self.normals(index, points)

    def inside(self, i, points, margin=1e-6):
        q = (points - self.centers[i]) / self.radii[i]
        return np.einsum("ij,ij->i", q, q) < (1.0 - margin) ** 2

    def aabb(self, i):
        return self.centers[i] - self.radii[i], self.centers[i] + self.radii[i]


@dataclass
class Capsules:
    """Segments ``a-b`` swept by a ball of radius ``r`` (stems, petioles, peduncles, pedicels)."""

    a: Float[np.ndarray, "n 3"]
    b: Float[np.ndarray, "n 3"]
    r: Float[np.ndarray, " n"]
    two_sided = False
    solid = True

    @property
    def n(self) -> int:
        return len(self.a)

    def bounding_spheres(self):
        return 0.5 * (self.a + self.b), 0.5 * np.linalg.norm(self.b - self.a, axis=1) + self.r

    def intersect(self, index, origin, directions):
        """Infinite cylinder ``|(oa + t d) x ba|^2 = r^2 |ba|^2``; if the hit's axial coordinate falls outside
        the segment the ray can only meet the end ball on that side (the balls lie inside the cylinder)."""
        pa, pb, r = self.a[index], self.b[index], self.r[index]
        d = directions
        ba = pb - pa
        oa = origin - pa
        baba = row_dot(ba, ba)
        bard = row_dot(d, ba)
        baoa = row_dot(oa, ba)
        rdoa = row_dot(oa, d)
        oaoa = row_dot(oa, oa)
        qa = np.maximum(baba - bard * bard, 1e-18)
        qb = baba * rdoa - baoa * bard
        qc = baba * oaoa - baoa * baoa - r * r * baba
        h = qb * qb - qa * qc
        t_body = (-qb - np.sqrt(np.maximum(h, 0.0))) / qa
        y = baoa + t_body * bard
        body = (h >= 0.0) & (y > 0.0) & (y < baba) & (t_body > EPS_T)
        cap_a = y <= 0.0
        ob = origin - pb
        b_cap = np.where(cap_a, rdoa, row_dot(ob, d))
        c_cap = np.where(cap_a, oaoa, row_dot(ob, ob)) - r * r
        h_cap = b_cap * b_cap - c_cap
        t_cap = -b_cap - np.sqrt(np.maximum(h_cap, 0.0))
        cap = (h >= 0.0) & ~body & (h_cap >= 0.0) & (t_cap > EPS_T)
        return np.where(body, t_body, np.where(cap, t_cap, np.inf))

    def axial(self, index, points):
        """Position along the segment, clamped to [0, 1]."""
        ba = self.b[index] - self.a[index]
        s = np.einsum("ij,ij->i", points - self.a[index], ba) / np.einsum("ij,ij->i", ba, ba)
        return np.clip(s, 0.0, 1.0)

    def normals(self, index, points):
        s = self.axial(index, points)
        closest = self.a[index] + s[:, None] * (self.b[index] - self.a[index])
        g = points - closest
        return g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)

    def areas(self):
        length = np.linalg.norm(self.b - self.a, axis=1)
        return 2.0 * np.pi * self.r * length + 4.0 * np.pi * self.r**2

    def sample(self, index, rng):
        """Body (area ``2 pi r L``) or one of the two half-balls (``4 pi r^2`` together), uniformly."""
        pa, pb, r = self.a[index], self.b[index], self.r[index][:, None]
        axis = pb - pa
        length = np.linalg.norm(axis, axis=1, keepdims=True)
        unit = axis / np.maximum(length, 1e-12)
        # A random unit vector perpendicular to the axis, and a random point on the unit sphere.
        perp = np.cross(unit, _unit_sphere(len(index), rng))
        perp /= np.maximum(np.linalg.norm(perp, axis=1, keepdims=True), 1e-12)
        ball = _unit_sphere(len(index), rng)
        along = np.einsum("ij,ij->i", ball, unit)[:, None]
        at_b = rng.uniform(size=(len(index), 1)) < 0.5
        ball = np.where(at_b == (along > 0), ball, -ball)  # the half-ball at b faces +axis, at a faces -axis
        on_body = rng.uniform(size=(len(index), 1)) * (length + 2.0 * r) < length
        normals = np.where(on_body, perp, ball)
        base = np.where(on_body, pa + rng.uniform(size=(len(index), 1)) * axis, np.where(at_b, pb, pa))
        return base + r * normals, normals

    def inside(self, i, points, margin=1e-6):
        pa, pb = self.a[i], self.b[i]
        ba = pb - pa
        s = np.clip((points - pa) @ ba / max(float(ba @ ba), 1e-18), 0.0, 1.0)
        d = points - (pa + s[:, None] * ba)
        return np.einsum("ij,ij->i", d, d) < (self.r[i] - margin) ** 2

    def aabb(self, i):
        lo = np.minimum(self.a[i], self.b[i]) - self.r[i]
        hi = np.maximum(self.a[i], self.b[i]) + self.r[i]
        return lo, hi
