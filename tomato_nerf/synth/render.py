"""Renders views of the analytic plant: first hits by exact CPU ray casting (:mod:`.raycast`), shaded under
the scene's sun and sky (:mod:`.lighting`).

Nothing depends on the view except visibility, so a surface point has one colour from every camera (sheets:
one per side), unless ``specular`` adds highlights on fruit. Colour is averaged over ``s x s`` sub-pixel rays
in linear light; mask and depth come from the pixel-centre ray alone (``s`` odd), so they are exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from jaxtyping import Bool, Float, UInt8

from tomato_nerf.synth import appearance
from tomato_nerf.synth.cameras import PinholeCamera
from tomato_nerf.synth.lighting import (
    LEAF_TRANSMISSION,
    SKY_BASE,
    SKY_UP,
    SUN_STRENGTH,
    ShadowMap,
    linear_to_srgb,
    srgb_to_linear,
    sun_direction,
)
from tomato_nerf.synth.marker import GroundMarker
from tomato_nerf.synth.materials import Materials
from tomato_nerf.synth.plant import Plant
from tomato_nerf.synth.raycast import Hits, OffsetGrid, PinholeGrid, RayGrid, cast
from tomato_nerf.synth.surroundings import Surroundings


class EnvironmentMap:
    """The background tabulated on an (elevation, azimuth) grid with bilinear lookup.

    Still a function of the ray direction alone, but evaluated once per scene instead of once per ray
    (the background covers most pixels). Texels are one pixel's angle wide (the sub-pixel rays then
    interpolate between them); only the band of elevations the cameras see is stored (clamped outside).
    """

    MAX_TEXELS = 6_000_000

    def __init__(self, function, texel: float, elevation_lo: float, elevation_hi: float):
        area = 2 * np.pi * max(elevation_hi - elevation_lo, texel)
        texel = max(texel, np.sqrt(area / self.MAX_TEXELS))
        self.n_az = int(np.ceil(2 * np.pi / texel))
        self.n_el = int(np.ceil((elevation_hi - elevation_lo) / texel)) + 2
        self.el_lo, self.el_step = elevation_lo, (elevation_hi - elevation_lo) / (self.n_el - 1)
        az = -np.pi + (np.arange(self.n_az) + 0.5) * (2 * np.pi / self.n_az)
        el = elevation_lo + np.arange(self.n_el) * self.el_step
        ee, aa = np.meshgrid(el, az, indexing="ij")
        dirs = np.stack([np.cos(ee) * np.cos(aa), np.cos(ee) * np.sin(aa), np.sin(ee)], axis=-1).reshape(-1, 3)
        self.table = srgb_to_linear(function(dirs)).reshape(self.n_el, self.n_az, 3).astype(np.float32)

    @classmethod
    def for_cameras(cls, function, cameras: list[PinholeCamera]) -> "EnvironmentMap":
        elevations = []
        for cam in cameras:
            edge = np.linspace(0.0, 1.0, 33)
            u = np.concatenate([edge, edge, np.zeros(33), np.ones(33)]) * cam.width
            v = np.concatenate([np.zeros(33), np.ones(33), edge, edge]) * cam.height
            d = np.stack([(u - cam.cx) / cam.fx, -(v - cam.cy) / cam.fy, -np.ones_like(u)], 1) @ cam.c2w[:3, :3].T
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            elevations.append(np.arcsin(np.clip(d[:, 2], -1, 1)))
            elevations.append([np.arcsin(np.clip(cam.forward[2], -1, 1))])
        elevations = np.concatenate(elevations)
        texel = 1.0 / max(max(c.fx, c.fy) for c in cameras)  # one pixel's angle at the image centre
        lo = max(float(elevations.min()) - 4 * texel, -np.pi / 2)
        hi = min(float(elevations.max()) + 4 * texel, np.pi / 2)
        return cls(function, texel, lo, hi)

    def __call__(self, directions: Float[np.ndarray, "n 3"]) -> Float[np.ndarray, "n 3"]:
        """Linear RGB for unit directions (bilinear, periodic in azimuth)."""
        az = np.arctan2(directions[:, 1], directions[:, 0])
        el = np.arcsin(np.clip(directions[:, 2], -1.0, 1.0))
        x = (az + np.pi) * (self.n_az / (2 * np.pi)) - 0.5
        y = np.clip((el - self.el_lo) / self.el_step, 0.0, self.n_el - 1.000001)
        x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
        fx, fy = (x - x0).astype(np.float32)[:, None], (y - y0).astype(np.float32)[:, None]
        x0 %= self.n_az
        x1 = (x0 + 1) % self.n_az
        t = self.table
        top = t[y0, x0] * (1 - fx) + t[y0, x1] * fx
        bottom = t[y0 + 1, x0] * (1 - fx) + t[y0 + 1, x1] * fx
        return top * (1 - fy) + bottom * fy


@dataclass
class Render:
    rgb: UInt8[np.ndarray, "h w 3"]
    mask: Bool[np.ndarray, "h w"]
    depth: Float[np.ndarray, "h w"]  # z-depth in metres, 0 on background


class PlantShading:
    """Materials and sun shadow map of one plant (in its own frame)."""

    def __init__(self, plant: Plant, seed: int, shadow_size: int, glossy_fruit: bool = False):
        self.glossy_fruit = glossy_fruit
        self.names = list(plant.groups())
        self.groups = list(plant.groups().values())
        self.materials = Materials(plant, seed)
        self.sun = sun_direction()
        self.shadow = ShadowMap(plant, self.sun, shadow_size)

    def shade(self, out: np.ndarray, hits: Hits, grid: RayGrid) -> None:
        """Write the linear RGB of every ray of ``grid`` that hits the plant (``hits.group >= 0``) into ``out``."""
        t, g, idx = hits.t.reshape(-1), hits.group.reshape(-1), hits.index.reshape(-1)
        for gi, (name, group) in enumerate(zip(self.names, self.groups)):
            sel = np.flatnonzero(g == gi)
            if len(sel) == 0:
                continue
            origin, d = grid.rays_at(sel)
            p = origin + t[sel, None] * d
            index = idx[sel]
            n = np.broadcast_to(group.normals(index, p), p.shape)
            back = np.einsum("ij,ij->i", n, d) > 0.0
            if group.two_sided:
                n = np.where(back[:, None], -n, n)
            else:
                back = np.zeros(len(sel), dtype=bool)
            albedo = srgb_to_linear(self.materials.albedo(name, index, p, back))
            ndl = n @ self.sun
            vis = self.shadow.visibility(p)
            light = SKY_BASE + SKY_UP * n[:, 2] + SUN_STRENGTH * np.maximum(ndl, 0.0) * vis
            colour = albedo * light[:, None].astype(np.float32)
            if name == "leaflets":
                through = (LEAF_TRANSMISSION * np.maximum(-ndl, 0.0) * vis)[:, None] * np.array([1.0, 1.1, 0.55])
                colour += albedo * through.astype(np.float32)
            if name == "fruit" and self.glossy_fruit:
                colour += (appearance.specular(n, d, self.sun) * vis)[:, None].astype(np.float32)
            out[sel] = colour


class Renderer:
    """Renders views of one plant; build once per scene (materials, shadow map), call per camera.

    With ``surroundings`` (``--background near``) the floor, walls and neighbour plants are ray-cast too
    and the nearest hit wins; the mask and depth are the target's pixels only (the target is the nearest
    hit). Without, the background is the direction-only environment (``--background infinity``).
    """

    def __init__(
        self,
        plant: Plant,
        seed: int,
        cameras: list[PinholeCamera],
        supersample: int = 3,
        shadow_size: int | None = None,
        surroundings: Surroundings | None = None,
        specular: bool = False,
        marker: GroundMarker | None = None,
    ):
        if supersample < 1 or supersample % 2 == 0:
            raise ValueError("supersample must be odd so that a sub-pixel ray sits at the pixel centre")
        self.plant, self.s = plant, supersample
        # Shadow texels about as fine as the image pixels: 4 x res, 128..1024.
        shadow_size = shadow_size or int(np.clip(4 * max(c.width for c in cameras), 128, 1024))
        self.target = PlantShading(plant, seed, shadow_size, specular)
        self.groups = self.target.groups
        self.environment = EnvironmentMap.for_cameras(self.target.materials.background, cameras)
        self.surroundings = surroundings
        # Neighbours are 1.5-3 m away, smaller in the image: a coarser shadow map does.
        around = surroundings.neighbours if surroundings else []
        self.neighbours = [PlantShading(n.plant, n.seed, max(shadow_size // 2, 128), specular) for n in around]
        self.marker = marker  # a printed marker on the ground (--marker-size), see :mod:`tomato_nerf.synth.marker`

    def radiance(self, hits: Hits, grid: RayGrid) -> Float[np.ndarray, "n 3"]:
        """Linear RGB of every ray of ``grid``, flattened (target plant in front of the environment)."""
        g = hits.group.reshape(-1)
        out = np.empty((len(g), 3), dtype=np.float32)
        bg = np.flatnonzero(g < 0)
        out[bg] = self.environment(grid.rays_at(bg)[1])
        self.target.shade(out, hits, grid)
        return out

    def _near(self, hits: Hits, grid: PinholeGrid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Linear RGB with the surroundings, the flat rays on which the target is the nearest hit, and the
        nearest plant hit (target or neighbour) of every flat ray."""
        sur = self.surroundings
        nearest = hits.t.reshape(-1).copy()
        owner = np.where(np.isfinite(nearest), 0, -1)  # 0 target, k + 1 neighbour k, -1 floor/wall/sky
        neighbour_hits = []
        for k, (nb, shading) in enumerate(zip(sur.neighbours, self.neighbours)):
            local = OffsetGrid(grid, nb.offset)
            h = cast(shading.groups, local)
            closer = h.t.reshape(-1) < nearest
            nearest[closer], owner[closer] = h.t.reshape(-1)[closer], k + 1
            neighbour_hits.append((local, h))
        origin, dirs = grid.rays_at(np.arange(len(nearest)))
        t_room, kind = sur.intersect(origin, dirs)
        owner[t_room < nearest] = -1
        out = np.empty((len(nearest), 3), dtype=np.float32)
        bg = np.flatnonzero(owner < 0)
        out[bg] = self.environment(dirs[bg])  # roof, seen over the walls
        room = bg[kind[bg] != 0]
        if len(room):
            p = origin + t_room[room, None] * dirs[room]
            n = sur.normals(p, kind[room])
            vis = np.ones(len(room))
            for shading, offset in [(self.target, np.zeros(3))] + [(s, nb.offset) for s, nb in zip(self.neighbours, sur.neighbours)]:
                # the plants' shadows on floor and walls, looked up only where the ray to the sun meets the plant's sphere
                box = shading.shadow.grid
                q = box.center - (p - offset)
                along = q @ self.target.sun
                near = np.flatnonzero((along > -box.extent) & (np.einsum("ij,ij->i", q, q) - along**2 < box.extent**2))
                vis[near] = np.minimum(vis[near], shading.shadow.visibility(p[near] - offset))
            light = SKY_BASE + SKY_UP * n[:, 2] + SUN_STRENGTH * np.maximum(n @ self.target.sun, 0.0) * vis
            out[room] = srgb_to_linear(sur.albedo(p, kind[room])) * light[:, None].astype(np.float32)
        for k, (local, h) in enumerate([(grid, hits)] + neighbour_hits):
            mine = Hits(h.t, np.where(owner.reshape(h.t.shape) == k, h.group, -1).astype(np.int8), h.index)
            (self.target if k == 0 else self.neighbours[k - 1]).shade(out, mine, local)
        return out, owner == 0, nearest

    def _marker(self, linear: np.ndarray, target: np.ndarray, nearest: np.ndarray, grid: PinholeGrid) -> None:
        """Paint the printed marker into ``linear`` (flat, linear RGB) where it is nearer than any plant
        (``nearest``, flat ray parameters) and clear ``target`` there. Only the rays in the image rectangle
        of the sheet's bounding sphere are tested. Light as on the floor: ``a + b + sun (n.l) vis`` with
        ``n = +z`` and the target's shadow map (neighbours stand too far away to shade it)."""
        marker = self.marker
        r0, r1, c0, c1 = (int(v[0]) for v in grid.rects(marker.centre[None], np.array([marker.bounding_radius])))
        if r1 <= r0 or c1 <= c0:
            return
        w = grid.shape[1]
        rays = (np.arange(r0, r1)[:, None] * w + np.arange(c0, c1)[None, :]).reshape(-1)
        origin, dirs = grid.rays_at(rays)
        t = marker.intersect(origin, dirs)
        on = t < nearest[rays]
        rays, t, dirs = rays[on], t[on], dirs[on]
        if len(rays) == 0:
            return
        p = origin + t[:, None] * dirs
        sun = self.target.sun
        light = SKY_BASE + SKY_UP + SUN_STRENGTH * max(float(sun[2]), 0.0) * self.target.shadow.visibility(p)
        linear[rays] = srgb_to_linear(marker.albedo(p)) * light[:, None].astype(np.float32)
        target.reshape(-1)[rays] = False

    def render(self, camera: PinholeCamera, gain: np.ndarray | None = None) -> Render:
        """One view; ``gain`` (3,) multiplies the linear colour (exposure / white balance drift)."""
        grid = PinholeGrid(camera, self.s)
        hits = cast(self.groups, grid)
        s, h, w = self.s, camera.height, camera.width
        if self.surroundings is None:
            linear = self.radiance(hits, grid)
            target = np.isfinite(hits.t)
            nearest = hits.t.reshape(-1)
        else:
            linear, target, nearest = self._near(hits, grid)
            target = target.reshape(hits.t.shape)
        if self.marker is not None:
            self._marker(linear, target, nearest, grid)
        linear = linear.reshape(h, s, w, s, 3).mean(axis=(1, 3))
        if gain is not None:
            linear = linear * np.asarray(gain, dtype=np.float32)
        rgb = np.round(linear_to_srgb(linear) * 255.0).astype(np.uint8)
        centre = s // 2
        t_centre = hits.t[centre::s, centre::s]
        mask = target[centre::s, centre::s]
        z = np.where(mask, t_centre, 0.0) * (grid.directions[centre::s, centre::s] @ camera.forward)
        return Render(rgb=rgb, mask=mask, depth=z)
