"""Surface colours (albedo, sRGB in [0, 1]) of every plant part, and the direction-only background.

All textures are solid (functions of the 3D point or of a part's own surface coordinates), so a point has
the same colour in every view. They carry detail at 2 mm - 3 cm so that SIFT finds features:
leaflets have a midrib, lateral veins and mottling; fruit have blotches, light speckles and a star-shaped
green calyx; stems have fine streaks; the pot a chevron band, dirt spots and a dark rim; the soil pebbles
and white perlite. The background is a greenhouse at infinity: a function of the ray direction only.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

from tomato_nerf.synth.noise import WaveNoise, smoothstep
from tomato_nerf.synth.plant import ROLE_MAIN_STEM, ROLE_TRUSS, Plant

RIPE_COLOURS = np.array([[0.80, 0.11, 0.06], [0.93, 0.48, 0.10], [0.46, 0.66, 0.20]], dtype=np.float32)


def _mix(a: np.ndarray, b, w: np.ndarray) -> np.ndarray:
    """Linear blend ``a (1 - w) + b w`` with per-point weight ``w``."""
    w = np.asarray(w, dtype=np.float32)[:, None]
    return a * (1.0 - w) + np.asarray(b, dtype=np.float32) * w


class Materials:
    """Texture functions for one plant; the noise fields are fixed by ``seed``."""

    def __init__(self, plant: Plant, seed: int):
        self.plant = plant
        rng = np.random.default_rng([seed, 7])
        self.blotch = WaveNoise(rng, 25.0, octaves=3)
        self.mottle = WaveNoise(rng, 40.0, octaves=4)
        self.fine = WaveNoise(rng, 160.0, octaves=3)
        self.speckle = WaveNoise(rng, 300.0, octaves=2, waves_per_octave=10)
        self.spots = WaveNoise(rng, 120.0, octaves=2, waves_per_octave=10)
        self.grit = WaveNoise(rng, 110.0, octaves=3, waves_per_octave=8)
        self.sky = WaveNoise(rng, 2.0, octaves=4, waves_per_octave=12)
        self.far = WaveNoise(rng, 9.0, octaves=4, waves_per_octave=12)
        self.skyline = WaveNoise(rng, 3.0, octaves=3, waves_per_octave=8, dim=2)

    # -- plant parts ---------------------------------------------------------------------------------
    def albedo(self, group: str, index: np.ndarray, points: np.ndarray, back: np.ndarray) -> Float[np.ndarray, "n 3"]:
        """Colour of ``points`` on primitives ``index`` of ``group``; ``back`` marks the reverse side of sheets."""
        return getattr(self, f"_{group}")(index, points, back).clip(0.0, 1.0).astype(np.float32)

    def _fruit(self, index, p, back):
        g, attrs = self.plant.fruit, self.plant.attrs["fruit"]
        q = (p - g.centers[index]) / g.radii[index]
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        ripeness = attrs["ripeness"][index]
        colour = RIPE_COLOURS[ripeness] * attrs["shade"][index].astype(np.float32)
        colour *= (1.0 + 0.25 * self.blotch(p))[:, None]
        shoulder = smoothstep(0.55, 0.9, q[:, 2]) * np.where(ripeness == 2, 0.0, 0.35)
        colour = _mix(colour, [0.62, 0.60, 0.18], shoulder)
        colour = _mix(colour, [1.0, 0.92, 0.72], 0.6 * smoothstep(1.2, 1.8, self.spots(p)))
        # Calyx: five sepals around the top pole, polar angle below theta_c (phi).
        theta = np.arccos(np.clip(q[:, 2], -1.0, 1.0))
        phi = np.arctan2(q[:, 1], q[:, 0]) + attrs["calyx_turn"][index]
        reach = np.minimum(0.9, 0.016 / g.radii[index, 0])
        star = reach * (0.28 + 0.72 * np.abs(np.cos(2.5 * phi)) ** 3)
        calyx = smoothstep(0.02, -0.02, theta - star)
        sepal = np.array([0.20, 0.40, 0.12], dtype=np.float32) * (1.0 + 0.2 * self.fine(p))[:, None]
        return colour * (1.0 - calyx[:, None]) + sepal * calyx[:, None]

    def _leaflets(self, index, p, back):
        g, attrs = self.plant.leaflets, self.plant.attrs["leaflets"]
        s, v = g.local(index, p)
        av = np.abs(v)
        colour = np.array([0.24, 0.44, 0.12], dtype=np.float32) * attrs["tint"][index].astype(np.float32)
        colour *= (1.0 + 0.22 * self.mottle(p) + 0.1 * self.fine(p))[:, None]
        light = np.array([0.58, 0.72, 0.36], dtype=np.float32)
        colour = _mix(colour, light, 0.6 * smoothstep(0.09, 0.03, av))  # midrib
        q = 7.0 * s + 2.2 * av  # lateral veins run towards the tip
        vein = smoothstep(0.40, 0.47, np.abs(np.mod(q, 1.0) - 0.5)) * smoothstep(0.04, 0.12, av) * smoothstep(1.0, 0.6, av)
        colour = _mix(colour, light, 0.45 * vein)
        # Minor veins: a net of lighter lines between the laterals, wobbling with the noise.
        wobble = 0.15 * self.fine(p * 0.5)
        net = np.minimum(np.abs(np.mod(18.0 * s - 3.0 * av + wobble, 1.0) - 0.5), np.abs(np.mod(9.0 * av + 4.0 * s + wobble, 1.0) - 0.5))
        colour = _mix(colour, light, 0.3 * smoothstep(0.36, 0.46, net) * smoothstep(0.05, 0.15, av))
        colour = _mix(colour, [0.50, 0.46, 0.15], 0.5 * smoothstep(1.3, 1.8, self.blotch(p + 3.0)))  # yellowed spots
        pale = (colour * np.float32(1.15) + np.float32(0.05)) * np.array([1.0, 1.05, 0.95], dtype=np.float32)
        return np.where(back[:, None], pale, colour)

    def _stalks(self, index, p, back):
        role = self.plant.attrs["stalks"]["role"][index]
        colour = np.where(
            (role == ROLE_TRUSS)[:, None],
            np.array([0.36, 0.50, 0.20], dtype=np.float32),
            np.array([0.31, 0.47, 0.17], dtype=np.float32),
        )
        soil_z = float(self.plant.soil.centers[0, 2])
        woody = smoothstep(soil_z + 0.14, soil_z, p[:, 2]) * (role == ROLE_MAIN_STEM)
        colour = _mix(colour, [0.42, 0.36, 0.20], 0.7 * woody)
        return colour * (1.0 + 0.14 * self.fine(p) + 0.08 * self.speckle(p))[:, None]

    def _pot(self, index, p, back):
        z = p[:, 2]
        top = float(self.plant.pot.height[0])
        colour = np.array([0.67, 0.34, 0.20], dtype=np.float32) * (1.0 + 0.08 * self.mottle(p) + 0.06 * self.grit(p))[:, None]
        arc = np.arctan2(p[:, 1], p[:, 0]) * np.float32(0.1)  # arc length on a 10 cm radius
        chevron = np.mod(arc / 0.025 + np.abs(z - 0.115) / 0.03, 1.0) < 0.4
        band = smoothstep(0.088, 0.092, z) * smoothstep(0.142, 0.138, z)
        colour = _mix(colour, [0.92, 0.86, 0.70], band * chevron)
        colour = _mix(colour, [0.30, 0.20, 0.14], 0.85 * smoothstep(0.7, 1.1, self.blotch(p * 1.5)))  # dirt spots
        colour = _mix(colour, [0.85, 0.70, 0.55], 0.7 * smoothstep(-0.9, -1.3, self.blotch(p * 1.5)))  # salt bloom
        colour = _mix(colour, [0.50, 0.24, 0.14], smoothstep(top - 0.014, top - 0.010, z))  # rim
        inner = np.array([0.33, 0.21, 0.13], dtype=np.float32) * (1.0 + 0.15 * self.grit(p))[:, None]
        return np.where(back[:, None], inner, colour)

    def _soil(self, index, p, back):
        colour = np.array([0.23, 0.15, 0.09], dtype=np.float32) * (1.0 + 0.22 * self.mottle(p * 2.0))[:, None]
        colour = _mix(colour, [0.50, 0.44, 0.36], smoothstep(1.0, 1.3, self.grit(p)))  # pebbles
        return _mix(colour, [0.93, 0.92, 0.88], smoothstep(1.9, 2.3, self.speckle(p)))  # perlite

    # -- background ----------------------------------------------------------------------------------
    def background(self, directions: Float[np.ndarray, "n 3"]) -> Float[np.ndarray, "n 3"]:
        """Greenhouse at infinity, a function of the unit ray direction only: a tiled floor, a band of far
        plants along the horizon, and a glazed roof with bars and purlins (each evaluated only where seen)."""
        d = np.asarray(directions, dtype=np.float32)
        elevation = np.arcsin(np.clip(d[:, 2], -1.0, 1.0))
        azimuth = np.arctan2(d[:, 1], d[:, 0])
        top_edge = 0.07 + 0.02 * self.skyline(np.stack([np.cos(azimuth), np.sin(azimuth)], axis=1))
        colour = np.zeros((len(d), 3), dtype=np.float32)
        floor_w = smoothstep(-0.04, -0.08, elevation)

        far = np.flatnonzero(floor_w < 1.0)  # distant plant rows up to the ragged top edge
        if len(far):
            df = d[far]
            c = np.array([0.20, 0.32, 0.18], dtype=np.float32) * (1.0 + 0.3 * self.far(df))[:, None]
            colour[far] = _mix(c, [0.55, 0.45, 0.25], 0.5 * smoothstep(1.3, 1.8, self.far(df * 1.7)))
        floor = np.flatnonzero(floor_w > 0.0)  # the direction's hit on a plane 1.5 units down, 0.6-unit tiles
        if len(floor):
            df = d[floor]
            down = np.maximum(-df[:, 2], 1e-3)
            gx, gy = 1.5 * df[:, 0] / down, 1.5 * df[:, 1] / down
            tile = np.minimum(np.abs(np.mod(gx / 0.6, 1.0) - 0.5), np.abs(np.mod(gy / 0.6, 1.0) - 0.5))
            c = np.array([0.52, 0.49, 0.45], dtype=np.float32) * (1.0 + 0.1 * self.sky(df) + 0.07 * self.far(df * 4.0))[:, None]
            c = _mix(c, [0.30, 0.28, 0.26], smoothstep(0.47, 0.49, tile) * smoothstep(-0.05, -0.15, df[:, 2]))
            colour[floor] = _mix(colour[floor], c, floor_w[floor])
        roof = np.flatnonzero(elevation > top_edge)  # glazing, bluer at the zenith, bars every 20 degrees
        if len(roof):
            el, az = elevation[roof], azimuth[roof]
            c = np.array([0.86, 0.88, 0.86], dtype=np.float32) * (1 + 0.04 * self.sky(d[roof]))[:, None]
            c = _mix(c, [0.62, 0.73, 0.86], np.clip(el / 1.2, 0, 1))
            bar = np.abs(np.mod(np.degrees(az) / 20.0, 1.0) - 0.5) > 0.47
            purlin = np.abs(np.mod(np.degrees(el) / 15.0, 1.0) - 0.5) > 0.46
            colour[roof] = _mix(c, [0.33, 0.35, 0.38], bar | purlin)
        return colour.clip(0.0, 1.0)
