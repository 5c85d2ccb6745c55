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

Sheets (``two_sided = True``: leaflets, pot wall, soil) have no inside and are seen from both sides.
Formulas: ray-quadric intersections (sphere scaled to an ellipsoid, cylinder with spherical caps, cone);
the plane shapes are a plane hit followed by a 2D inside test.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from jaxtyping import Float

EPS_T = 1e-7  # smallest accepted ray parameter (m)


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Row-wise dot product of ``(m, 3)`` arrays."""
    return np.einsum("ij,ij->i", x, y)


def _unit_sphere(count: int, rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=(count, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _rejection(draw, accept, count: int) -> np.ndarray:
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
        a = _dot(dd, dd)
        b = _dot(oc, dd)
        disc = b * b - a * (_dot(oc, oc) - 1.0)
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
        n = _rejection(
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
        baba = _dot(ba, ba)
        bard = _dot(d, ba)
        baoa = _dot(oa, ba)
        rdoa = _dot(oa, d)
        oaoa = _dot(oa, oa)
        qa = np.maximum(baba - bard * bard, 1e-18)
        qb = baba * rdoa - baoa * bard
        qc = baba * oaoa - baoa * baoa - r * r * baba
        h = qb * qb - qa * qc
        t_body = (-qb - np.sqrt(np.maximum(h, 0.0))) / qa
        y = baoa + t_body * bard
        body = (h >= 0.0) & (y > 0.0) & (y < baba) & (t_body > EPS_T)
        cap_a = y <= 0.0
        ob = origin - pb
        b_cap = np.where(cap_a, rdoa, _dot(ob, d))
        c_cap = np.where(cap_a, oaoa, _dot(ob, ob)) - r * r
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


@dataclass
class Leaflets:
    """Flat leaflets: plane through ``centers`` spanned by ``axis_u`` (base to tip) and ``axis_v``.

    In leaflet coordinates ``s = u / half_length`` in [-1, 1] the half-width is
    ``w(s) = half_width (1 - s^2)^0.6 (1 - taper s) (1 - tooth_depth |sin(teeth pi (s + 1) / 2)|)``:
    an ovate blade with a pointed tip and a toothed margin.
    """

    centers: Float[np.ndarray, "n 3"]
    axis_u: Float[np.ndarray, "n 3"]
    axis_v: Float[np.ndarray, "n 3"]
    half_length: Float[np.ndarray, " n"]
    half_width: Float[np.ndarray, " n"]
    taper: Float[np.ndarray, " n"]
    teeth: Float[np.ndarray, " n"]
    tooth_depth: Float[np.ndarray, " n"]
    normal: Float[np.ndarray, "n 3"] = field(init=False)
    two_sided = True
    solid = False

    def __post_init__(self):
        self.normal = np.cross(self.axis_u, self.axis_v)

    @property
    def n(self) -> int:
        return len(self.centers)

    def width(self, index, s):
        """Half-width ``w(s)`` of leaflets ``index`` at ``s`` (0 outside [-1, 1])."""
        s = np.clip(s, -1.0, 1.0)
        blade = (1.0 - s * s) ** 0.6 * (1.0 - self.taper[index] * s)
        teeth = 1.0 - self.tooth_depth[index] * np.abs(np.sin(self.teeth[index] * np.pi * 0.5 * (s + 1.0)))
        return self.half_width[index] * blade * teeth

    def bounding_spheres(self):
        return self.centers, np.hypot(self.half_length, self.half_width * (1.0 + self.taper))

    def local(self, index, points):
        """Leaflet coordinates ``(s, v / w(s))`` of points on the plane."""
        q = points - self.centers[index]
        s = np.einsum("ij,ij->i", q, self.axis_u[index]) / self.half_length[index]
        v = np.einsum("ij,ij->i", q, self.axis_v[index])
        return s, v / np.maximum(self.width(index, s), 1e-9)

    def intersect(self, index, origin, directions):
        oc = origin - self.centers[index]
        denom = _dot(directions, self.normal[index])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -_dot(oc, self.normal[index]) / denom
            u = (_dot(oc, self.axis_u[index]) + t * _dot(directions, self.axis_u[index])) / self.half_length[index]
            v = _dot(oc, self.axis_v[index]) + t * _dot(directions, self.axis_v[index])
            hit = (np.abs(u) < 1.0) & (t > EPS_T)
        hit &= np.abs(v) < self.width(index, u)
        return np.where(hit, t, np.inf)

    def normals(self, index, points):
        return self.normal[index]

    def _blade_area(self, i, steps=512):
        s = np.linspace(-1.0, 1.0, steps)
        w = 2.0 * self.width(np.full(steps, i), s)
        return float(np.sum(0.5 * (w[1:] + w[:-1]) * np.diff(s)) * self.half_length[i])  # trapezoid rule

    def areas(self):
        return np.array([self._blade_area(i) for i in range(self.n)])

    def sample(self, index, rng):
        """Uniform in the bounding rectangle, rejected outside the blade."""
        wmax = self.half_width[index] * (1.0 + self.taper[index])

        def draw(rows_count):
            return rng.uniform(-1.0, 1.0, size=(rows_count, 2))

        def accept(sv, rows):
            return np.abs(sv[:, 1] * wmax[rows]) < self.width(index[rows], sv[:, 0])

        sv = _rejection(draw, accept, len(index))
        u = sv[:, :1] * self.half_length[index][:, None]
        v = sv[:, 1:] * wmax[:, None]
        points = self.centers[index] + u * self.axis_u[index] + v * self.axis_v[index]
        return points, self.normal[index]

    def outline(self, i, steps=256):
        """Points on the blade's margin (for exact bounds)."""
        s = np.linspace(-1.0, 1.0, steps)
        w = self.width(np.full(steps, i), s)
        u = s * self.half_length[i]
        both = np.concatenate([np.stack([u, w], 1), np.stack([u, -w], 1)])
        return self.centers[i] + both[:, :1] * self.axis_u[i] + both[:, 1:] * self.axis_v[i]

    def aabb(self, i):
        pts = self.outline(i)
        return pts.min(axis=0), pts.max(axis=0)


@dataclass
class Frustums:
    """Open truncated cones about the z axis (the pot wall): ``x^2 + y^2 = (r0 + k z)^2``, ``0 <= z - z0 <= h``."""

    base_z: Float[np.ndarray, " n"]
    height: Float[np.ndarray, " n"]
    r_bottom: Float[np.ndarray, " n"]
    r_top: Float[np.ndarray, " n"]
    two_sided = True
    solid = False

    @property
    def n(self) -> int:
        return len(self.height)

    def _slope(self, i):
        return (self.r_top[i] - self.r_bottom[i]) / self.height[i]

    def radius_at(self, i, z):
        return self.r_bottom[i] + self._slope(i) * (z - self.base_z[i])

    def bounding_spheres(self):
        centers = np.stack([np.zeros(self.n), np.zeros(self.n), self.base_z + 0.5 * self.height], 1)
        return centers, np.hypot(np.maximum(self.r_top, self.r_bottom), 0.5 * self.height)

    def intersect(self, index, origin, directions):
        k = self._slope(index)
        o = np.broadcast_to(origin, directions.shape)
        dx, dy, dz = directions.T
        ox, oy, oz = o[:, 0], o[:, 1], o[:, 2] - self.base_z[index]
        ro = self.r_bottom[index] + k * oz
        qa = dx * dx + dy * dy - k * k * dz * dz
        qb = 2.0 * (ox * dx + oy * dy - k * dz * ro)
        qc = ox * ox + oy * oy - ro * ro
        disc = qb * qb - 4.0 * qa * qc
        root = np.sqrt(np.maximum(disc, 0.0))
        with np.errstate(invalid="ignore", divide="ignore"):
            t1 = (-qb - root) / (2.0 * qa)
            t2 = (-qb + root) / (2.0 * qa)
        near, far = np.minimum(t1, t2), np.maximum(t1, t2)
        best = np.full(len(directions), np.inf)
        for t in (far, near):  # near last so it wins when both are valid
            z = oz + t * dz
            ok = (disc >= 0.0) & (t > EPS_T) & (z >= 0.0) & (z <= self.height[index])
            best = np.where(ok, t, best)
        return best

    def normals(self, index, points):
        k = self._slope(index)
        r = self.r_bottom[index] + k * (points[:, 2] - self.base_z[index])
        g = np.stack([points[:, 0], points[:, 1], -k * r], axis=1)
        return g / np.linalg.norm(g, axis=1, keepdims=True)

    def areas(self):
        slant = np.hypot(self.height, self.r_top - self.r_bottom)
        return np.pi * (self.r_top + self.r_bottom) * slant

    def sample(self, index, rng):
        """Area grows linearly with r(z), so r^2 is uniform between r_bottom^2 and r_top^2."""
        r = np.sqrt(rng.uniform(self.r_bottom[index] ** 2, self.r_top[index] ** 2))
        z = self.base_z[index] + (r - self.r_bottom[index]) / self._slope(index)
        phi = rng.uniform(0.0, 2.0 * np.pi, size=len(index))
        points = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
        return points, self.normals(index, points)

    def aabb(self, i):
        r = max(self.r_top[i], self.r_bottom[i])
        return np.array([-r, -r, self.base_z[i]]), np.array([r, r, self.base_z[i] + self.height[i]])


@dataclass
class Discs:
    """Horizontal discs facing +z (the soil surface): ``z = z_c``, ``(x - x_c)^2 + (y - y_c)^2 <= r^2``."""

    centers: Float[np.ndarray, "n 3"]
    radius: Float[np.ndarray, " n"]
    two_sided = True
    solid = False

    @property
    def n(self) -> int:
        return len(self.centers)

    def bounding_spheres(self):
        return self.centers, self.radius

    def intersect(self, index, origin, directions):
        rel = np.broadcast_to(origin, directions.shape) - self.centers[index]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -rel[:, 2] / directions[:, 2]
        x = rel[:, 0] + t * directions[:, 0]
        y = rel[:, 1] + t * directions[:, 1]
        hit = (t > EPS_T) & (x * x + y * y < self.radius[index] ** 2)
        return np.where(hit, t, np.inf)

    def normals(self, index, points):
        return np.repeat(np.array([[0.0, 0.0, 1.0]]), len(points), axis=0)

    def areas(self):
        return np.pi * self.radius**2

    def sample(self, index, rng):
        r = self.radius[index] * np.sqrt(rng.uniform(size=len(index)))
        phi = rng.uniform(0.0, 2.0 * np.pi, size=len(index))
        points = self.centers[index] + np.stack([r * np.cos(phi), r * np.sin(phi), np.zeros(len(index))], axis=1)
        return points, self.normals(index, points)

    def aabb(self, i):
        c, r = self.centers[i], self.radius[i]
        return c - np.array([r, r, 0.0]), c + np.array([r, r, 0.0])
