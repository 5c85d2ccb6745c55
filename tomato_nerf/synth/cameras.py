"""Pinhole cameras on a circular orbit at constant height (the paper's capture), nerfstudio conventions.

Poses are camera-to-world 4x4 in the OpenGL convention nerfstudio's ``transforms.json`` uses: camera x
right, y up, looking down -z. A pixel ``(row i, col j)`` is the ray through ``u = j + 0.5``,
``v = i + 0.5`` (pixel centres, as ``Cameras.generate_rays``): camera direction
``((u - cx) / fx, -(v - cy) / fy, -1)``. Depth is z-depth: distance along the viewing axis.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
from jaxtyping import Float


@dataclass
class PinholeCamera:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    c2w: Float[np.ndarray, "4 4"]

    @property
    def position(self) -> np.ndarray:
        return self.c2w[:3, 3]

    @property
    def forward(self) -> np.ndarray:
        return -self.c2w[:3, 2]

    def pixel_directions(self, supersample: int = 1) -> Float[np.ndarray, "h w 3"]:
        """Unit world directions through ``supersample x supersample`` sub-pixel centres of every pixel."""
        s = supersample
        u = (np.arange(self.width * s) + 0.5) / s
        v = (np.arange(self.height * s) + 0.5) / s
        uu, vv = np.meshgrid(u, v)
        cam = np.stack([(uu - self.cx) / self.fx, -(vv - self.cy) / self.fy, -np.ones_like(uu)], axis=-1)
        world = cam @ self.c2w[:3, :3].T
        return world / np.linalg.norm(world, axis=-1, keepdims=True)

    def project(self, points: Float[np.ndarray, "n 3"]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel coordinates ``(u, v)`` (pixel centres at half-integers) and z-depth of world points."""
        cam = (points - self.position) @ self.c2w[:3, :3]  # world -> camera (rotation is orthonormal)
        z = -cam[:, 2]
        return self.cx + self.fx * cam[:, 0] / z, self.cy - self.fy * cam[:, 1] / z, z

    def sphere_rects(self, centers: np.ndarray, radii: np.ndarray, supersample: int = 1) -> tuple[np.ndarray, ...]:
        """Rows/cols ``[r0, r1) x [c0, c1)`` of the sub-pixel grid that each sphere's image can touch
        (empty when ``r0 >= r1`` or ``c0 >= c1``).

        Exact bounds of the projected sphere: in camera coordinates (X right, Y up, Z forward) the
        tangent planes through the eye give ``X/Z = (X Z -+ r sqrt(X^2 + Z^2 - r^2)) / (Z^2 - r^2)``.
        A sphere reaching behind the eye plane gets the whole image.
        """
        s = supersample
        h, w = self.height * s, self.width * s
        rel = np.asarray(centers) - self.position
        X, Y, Z = rel @ self.c2w[:3, 0], rel @ self.c2w[:3, 1], rel @ self.forward
        r = np.asarray(radii, dtype=float)
        front = Z > r * 1.0001
        den = np.where(front, Z * Z - r * r, 1.0)
        rx = r * np.sqrt(X * X + den) / den
        ry = r * np.sqrt(Y * Y + den) / den
        mx, my = X * Z / den, Y * Z / den
        x_lo, x_hi = self.cx + self.fx * (mx - rx), self.cx + self.fx * (mx + rx)
        y_lo, y_hi = self.cy - self.fy * (my + ry), self.cy - self.fy * (my - ry)
        c0 = np.floor(x_lo * s - 0.5).astype(np.int64)
        c1 = np.ceil(x_hi * s - 0.5).astype(np.int64) + 1
        r0 = np.floor(y_lo * s - 0.5).astype(np.int64)
        r1 = np.ceil(y_hi * s - 0.5).astype(np.int64) + 1
        straddles = ~front & (Z + r > 0.0)
        c0, r0 = np.where(straddles, 0, c0), np.where(straddles, 0, r0)
        c1, r1 = np.where(straddles, w, c1), np.where(straddles, h, r1)
        behind = ~front & ~straddles
        c1, r1 = np.where(behind, 0, c1), np.where(behind, 0, r1)
        return np.clip(r0, 0, h), np.clip(r1, 0, h), np.clip(c0, 0, w), np.clip(c1, 0, w)


def look_at(position: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0)) -> Float[np.ndarray, "4 4"]:
    """OpenGL camera-to-world: columns right, up, back (-forward), position."""
    forward = target - position
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(up, dtype=float))
    right /= np.linalg.norm(right)
    cam_up = np.cross(right, forward)
    c2w = np.eye(4)
    c2w[:3, 0], c2w[:3, 1], c2w[:3, 2], c2w[:3, 3] = right, cam_up, -forward, position
    return c2w


def focal_from_fov(res: int, fov_deg: float) -> float:
    """``f = (res / 2) / tan(fov / 2)`` in pixels."""
    return 0.5 * res / np.tan(np.radians(fov_deg) / 2.0)


def fit_orbit_radius(
    points: np.ndarray, center: np.ndarray, fov_deg: float, elevation_deg: float, fill: float = 0.9, azimuths: int = 72
) -> float:
    """Smallest horizontal orbit radius at which all ``points`` (a sample of the surface) stay within
    ``fill`` of the half-frame from every azimuth, the camera at elevation ``elevation_deg`` looking at ``center``.

    For a viewing direction ``u`` (centre to camera, unit) the camera frame does not depend on the distance
    ``D``: a point at ``q = p - center`` has camera coordinates ``X = q.right``, ``Y = q.up``,
    ``Z = D - q.u``, so ``|X|, |Y| <= L Z`` with ``L = fill tan(fov / 2)`` means
    ``D >= q.u + max(|X|, |Y|) / L``; the horizontal radius is ``D cos(elevation)``.
    """
    q = np.asarray(points, dtype=float) - center
    limit = fill * np.tan(np.radians(fov_deg) / 2.0)
    el = np.radians(elevation_deg)
    needed = 0.0
    for az in np.linspace(0, 2 * np.pi, azimuths, endpoint=False):
        u = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        c2w = look_at(center + u, center)
        x, y = np.abs(q @ c2w[:3, 0]), np.abs(q @ c2w[:3, 1])
        needed = max(needed, float(np.max(q @ u + np.maximum(x, y) / limit)))
    return needed * np.cos(el)


WOBBLE_HEIGHT_CYCLES, WOBBLE_RADIUS_CYCLES = 3, 2
"""Periods per orbit of the hand-held wobble (whole numbers: the path closes smoothly on itself)."""


def wobble_offsets(views: int, wobble: float) -> tuple[np.ndarray, np.ndarray]:
    """(height, radius) offsets in metres of a smooth hand-held orbit, view ``k`` at phase ``t = k / views``:

    ``dh = M sin(2 pi 3 t + pi / 4)``, ``dr = M sin(2 pi 2 t)``, ``M = wobble``: three slow bobs up and down
    and two in and out per turn; neighbouring views differ by at most ``2 pi 3 M / views``.
    """
    t = np.arange(views) / views
    if wobble <= 0:
        return np.zeros(views), np.zeros(views)
    return wobble * np.sin(2 * np.pi * WOBBLE_HEIGHT_CYCLES * t + np.pi / 4), wobble * np.sin(2 * np.pi * WOBBLE_RADIUS_CYCLES * t)


def orbit_cameras(
    center: np.ndarray,
    radius: float,
    camera_height: float,
    views: int,
    res: int,
    fov_deg: float,
    height_jitter: float = 0.0,
    rng: Optional[np.random.Generator] = None,
    wobble: float = 0.0,
    arc_deg: float = 360.0,
) -> list[PinholeCamera]:
    """``views`` cameras evenly spaced in azimuth on a horizontal circle, all looking at ``center``.

    ``arc_deg`` < 360: a partial orbit, the views spread evenly from azimuth 0 to ``arc_deg`` (both ends taken).

    ``height_jitter`` (m) adds a uniform offset in ``[-j, j]`` to each camera's height (a hand-held phone,
    independent per view); ``wobble`` (m) moves them along the smooth path of :func:`wobble_offsets`
    (a hand-held video: height and radius vary slowly along the orbit).
    """
    f = focal_from_fov(res, fov_deg)
    offsets = np.zeros(views) if height_jitter <= 0 else (rng or np.random.default_rng(0)).uniform(-height_jitter, height_jitter, views)
    dh, dr = wobble_offsets(views, wobble)
    cams = []
    full = arc_deg >= 360.0
    for k in range(views):
        az = np.radians(arc_deg) * k / (views if full else max(views - 1, 1))
        r = radius + dr[k]
        pos = np.array([center[0] + r * np.cos(az), center[1] + r * np.sin(az), camera_height + offsets[k] + dh[k]])
        cams.append(PinholeCamera(res, res, f, f, res / 2.0, res / 2.0, look_at(pos, center)))
    return cams


@dataclass(frozen=True)
class CameraPath:
    """How the phone moves round the plant beyond the default level orbit (the capture-condition sweep)."""

    radius: float = 0.0
    """Horizontal orbit radius (m); 0: the smallest at which the plant fills the frame (``fill``)."""
    arc_deg: float = 360.0
    """Azimuth the orbit covers (180, 270: a plant against a wall or in a row)."""
    second_elevation_deg: Optional[float] = None
    """A second loop at this elevation (half the views each): a low and a high pass."""

    def elevations(self, elevation_deg: float) -> list[float]:
        return [elevation_deg] if self.second_elevation_deg is None else [elevation_deg, self.second_elevation_deg]


def path_cameras(
    center: np.ndarray, radius: float, views: int, res: int, fov_deg: float, elevations: list[float], arc_deg: float = 360.0,
    height_jitter: float = 0.0, rng: Optional[np.random.Generator] = None, wobble: float = 0.0,
) -> list[PinholeCamera]:
    """One orbit per elevation (height ``center_z + radius tan(elevation)``), the views split evenly between them
    in capture order (the first loop, then the next)."""
    counts = [len(part) for part in np.array_split(np.arange(views), len(elevations))]
    cameras: list[PinholeCamera] = []
    for count, elevation in zip(counts, elevations):
        height = float(center[2] + radius * np.tan(np.radians(elevation)))
        cameras += orbit_cameras(center, radius, height, count, res, fov_deg, height_jitter, rng, wobble, arc_deg)
    return cameras
