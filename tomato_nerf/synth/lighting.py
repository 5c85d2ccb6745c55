"""The light of every synthetic scene: a fixed sun with a shadow map, a sky term, and sRGB <-> linear light.

Shading is Lambertian under the sun (``SUN_STRENGTH``, shadowed by the plant's :class:`ShadowMap`) plus a sky
term ``SKY_BASE + SKY_UP n_z``; leaflets also let ``LEAF_TRANSMISSION`` of the sunlight through from behind.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

from tomato_nerf.synth.plant import Plant
from tomato_nerf.synth.raycast import OrthoGrid, cast

SUN_ELEVATION_DEG, SUN_AZIMUTH_DEG = 50.0, 35.0
SUN_STRENGTH = 0.85
SKY_BASE, SKY_UP = 0.30, 0.12
LEAF_TRANSMISSION = 0.35


def sun_direction() -> np.ndarray:
    el, az = np.radians(SUN_ELEVATION_DEG), np.radians(SUN_AZIMUTH_DEG)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    c = np.clip(c, 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


class ShadowMap:
    """Depth map of the plant seen from the sun (orthographic); 3x3 percentage-closer filtering."""

    def __init__(self, plant: Plant, direction: np.ndarray, size: int = 512):
        center, radius = plant.bounding_sphere()
        self.grid = OrthoGrid(center, radius, direction, size)
        self.depth = cast(list(plant.groups().values()), self.grid).t
        self.bias = 1.5 * self.grid.texel + 0.002

    def visibility(self, points: Float[np.ndarray, "n 3"]) -> Float[np.ndarray, " n"]:
        x, y, d = self.grid.coords(points)
        col, row = np.round(x).astype(int), np.round(y).astype(int)
        h, w = self.depth.shape
        lit = np.zeros(len(points))
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = np.clip(row + dr, 0, h - 1), np.clip(col + dc, 0, w - 1)
                lit += d <= self.depth[rr, cc] + self.bias
        return lit / 9.0
