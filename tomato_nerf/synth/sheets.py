"""The sheets among the analytic primitives (:mod:`.primitives` gives the interface): ``two_sided = True``,
no inside, seen from both sides -- leaflets, the pot wall (a cone frustum) and the soil (a disc).

Formulas: the cone is a ray-quadric intersection; the plane shapes are a plane hit followed by a 2D inside
test.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from jaxtyping import Float

from tomato_nerf.synth.primitives import EPS_T, rejection_sample, row_dot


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
        denom = row_dot(directions, self.normal[index])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -row_dot(oc, self.normal[index]) / denom
            u = (row_dot(oc, self.axis_u[index]) + t * row_dot(directions, self.axis_u[index])) / self.half_length[index]
            v = row_dot(oc, self.axis_v[index]) + t * row_dot(directions, self.axis_v[index])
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

        sv = rejection_sample(draw, accept, len(index))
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
