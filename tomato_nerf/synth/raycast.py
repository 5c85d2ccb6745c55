"""Exact CPU ray casting of the analytic primitives: a z-buffer over primitives, culled by projected bounds.

For each primitive only the rays inside the image rectangle of its bounding sphere are intersected, so the
cost grows with the area the plant covers, not with rays x primitives. The rays come from a grid: a
camera's sub-pixel rays (:class:`PinholeGrid`), parallel rays from the sun (:class:`OrthoGrid`), or a
grid's rays in the frame of a neighbour plant (:class:`OffsetGrid`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from jaxtyping import Float

from tomato_nerf.synth.cameras import PinholeCamera


class RayGrid(Protocol):
    shape: tuple[int, int]

    def rects(self, centers: np.ndarray, radii: np.ndarray) -> tuple[np.ndarray, ...]: ...

    def rays_at(self, flat: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


class PinholeGrid:
    """Sub-pixel rays of one camera."""

    def __init__(self, camera: PinholeCamera, supersample: int):
        self.camera, self.s = camera, supersample
        self.directions = camera.pixel_directions(supersample)
        self.shape = self.directions.shape[:2]
        self._flat = self.directions.reshape(-1, 3)

    def rects(self, centers, radii):
        return self.camera.sphere_rects(centers, radii, self.s)

    def rays_at(self, flat):
        return self.camera.position, self._flat[flat]


class OrthoGrid:
    """Parallel rays along ``-direction`` covering the disc of radius ``extent`` about ``center``."""

    def __init__(self, center: np.ndarray, extent: float, direction: np.ndarray, size: int):
        helper = np.array([1.0, 0.0, 0.0]) if abs(direction[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        self.e1 = np.cross(direction, helper)
        self.e1 /= np.linalg.norm(self.e1)
        self.e2 = np.cross(direction, self.e1)
        self.center, self.extent, self.direction = center, extent, direction
        self.texel = 2.0 * extent / size
        self.start = center + direction * (extent + 0.05)  # the plane the rays leave from
        coord = (np.arange(size) + 0.5) * self.texel - extent
        xx, yy = np.meshgrid(coord, coord)
        self._origins = (self.start + xx[..., None] * self.e1 + yy[..., None] * self.e2).reshape(-1, 3)
        self.shape = (size, size)

    def coords(self, points):
        """Grid (col, row) as floats and distance from the start plane."""
        rel = points - self.start
        x = (rel @ self.e1 + self.extent) / self.texel - 0.5
        y = (rel @ self.e2 + self.extent) / self.texel - 0.5
        return x, y, -(rel @ self.direction)

    def rects(self, centers, radii):
        x, y, _ = self.coords(np.asarray(centers))
        r = radii / self.texel + 1.0
        h, w = self.shape
        c0, c1 = np.maximum(np.floor(x - r), 0), np.minimum(np.ceil(x + r) + 1, w)
        r0, r1 = np.maximum(np.floor(y - r), 0), np.minimum(np.ceil(y + r) + 1, h)
        return tuple(v.astype(np.int64) for v in (r0, r1, c0, c1))

    def rays_at(self, flat):
        return self._origins[flat], np.broadcast_to(-self.direction, (len(flat), 3))


@dataclass
class Hits:
    t: Float[np.ndarray, "h w"]  # ray parameter of the first hit, inf on background
    group: np.ndarray  # (h, w) int8 index into the group list, -1 on background
    index: np.ndarray  # (h, w) int32 primitive within its group


def _ray_primitive_pairs(r0, r1, c0, c1, width, prims):
    """All (flat ray index, primitive) pairs inside the primitives' rectangles, without a Python loop."""
    cols = np.maximum(c1 - c0, 0)
    counts = np.maximum(r1 - r0, 0) * cols
    counts_p = counts[prims]
    prim = np.repeat(prims, counts_p)
    start = np.cumsum(counts_p) - counts_p
    k = np.arange(len(prim)) - np.repeat(start, counts_p)
    cw = cols[prim]
    return (r0[prim] + k // cw) * width + (c0[prim] + k % cw), prim


def cast(groups: list, grid: RayGrid, budget: int = 2_000_000) -> Hits:
    """First hit of every ray of ``grid`` with the primitives of ``groups`` (z-buffer).

    Every primitive is tested only against the rays in the image rectangle of its bounding sphere; the
    (ray, primitive) pairs are intersected in batches of at most ``budget`` and the nearest hit per ray wins.
    """
    h, w = grid.shape
    found_t, found_ray, found_group, found_index = [], [], [], []
    for gi, group in enumerate(groups):
        centers, radii = group.bounding_spheres()
        r0, r1, c0, c1 = grid.rects(centers, radii)
        counts = np.maximum(r1 - r0, 0) * np.maximum(c1 - c0, 0)
        prims = np.flatnonzero(counts)
        # Split the primitives so that each batch holds at most ``budget`` pairs (one primitive at least).
        batch_of = np.cumsum(counts[prims]) // budget
        for b in np.unique(batch_of):
            ray, prim = _ray_primitive_pairs(r0, r1, c0, c1, w, prims[batch_of == b])
            origin, dirs = grid.rays_at(ray)
            t = group.intersect(prim, origin, dirs)
            hit = np.isfinite(t)
            found_t.append(t[hit])
            found_ray.append(ray[hit])
            found_index.append(prim[hit])
            found_group.append(np.full(int(hit.sum()), gi, dtype=np.int8))
    t_buf = np.full(h * w, np.inf)
    g_buf = np.full(h * w, -1, dtype=np.int8)
    i_buf = np.zeros(h * w, dtype=np.int32)
    if found_t:
        t, ray = np.concatenate(found_t), np.concatenate(found_ray)
        order = np.lexsort((t, ray))  # by ray, nearest first
        ray_sorted = ray[order]
        first = order[np.r_[True, ray_sorted[1:] != ray_sorted[:-1]]] if len(ray) else order
        t_buf[ray[first]] = t[first]
        g_buf[ray[first]] = np.concatenate(found_group)[first]
        i_buf[ray[first]] = np.concatenate(found_index)[first]
    return Hits(t_buf.reshape(h, w), g_buf.reshape(h, w), i_buf.reshape(h, w))


class OffsetGrid:
    """The rays of ``grid`` in the frame of a plant standing at ``offset`` (a neighbour): origins shifted by
    ``-offset``; the ray parameter ``t`` is the same in both frames, so hits compare directly."""

    def __init__(self, grid: RayGrid, offset: np.ndarray):
        self.grid, self.offset = grid, np.asarray(offset, dtype=float)
        self.shape = grid.shape

    def rects(self, centers, radii):
        return self.grid.rects(np.asarray(centers) + self.offset, radii)

    def rays_at(self, flat):
        origin, dirs = self.grid.rays_at(flat)
        return origin - self.offset, dirs



def coarse_camera(camera: PinholeCamera, res: int) -> PinholeCamera:
    """A copy of ``camera`` at most ``res`` px wide (same field of view and pose): one ray per coarse pixel."""
    scale = min(1.0, res / camera.width)
    w, h = max(1, round(camera.width * scale)), max(1, round(camera.height * scale))
    return PinholeCamera(w, h, camera.fx * scale, camera.fy * scale, camera.cx * scale, camera.cy * scale, camera.c2w)
