"""Which points may be fruit, by colour (CIELAB, scikit-image): ripening fruit and green fruit apart.

- ripening (breakers to red): hue angle 15-95 degrees (red, orange, tannish-yellow), chroma >= 40, L* >= 20:
  saturated warm colours; leaves and stems are never this warm, a terracotta pot partly is (the shape tests
  in :mod:`.fruit` reject it);
- green fruit: hue 100-131 degrees, chroma >= 35, L* >= the plant's median green + 10, clipped to 35-55 (leaves
  and stems; their hue, ~127-133, overlaps a green fruit's), so leaf veins and sunlit stems pass too: only round
  clusters are kept as fruit (:mod:`.fruit`). With the cloud's normals, any plant green on a round surface as well
  (:func:`round_surface_mask`): the shaded side of a green fruit is as dark as a leaf.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
from jaxtyping import Bool, Float

from tomato_nerf.traits.ripeness import chroma, hue_angle, lab_of

SEGMENTATION_METHOD = (
    "colour segmentation in CIELAB (scikit-image): ripening fruit = hue 15-95 deg, chroma >= 40, L* >= 20; "
    "green fruit = hue 100-131 deg, chroma >= 35, L* >= the plant's median green + 10 (35-55), or (with the cloud's "
    "normals) any plant green (hue 100-140, chroma >= 20) on a round surface (principal curvatures of one sign, "
    "k2 >= 0.3 k1, radii within fruit sizes); green fruit kept from 15 mm (metric) and from 0.78 of the median "
    "ripening fruit's diameter (two or more found; 0.65 for one carrying half a whole fruit's points), not when a loose "
    "fit (RMS over 6 % of the radius) carries under 20 % of them; clusters that are not round are dropped"
)


GREEN_LIGHTER_BY = 10.0


@dataclass(frozen=True)
class FruitColourMasks:
    ripening: Bool[np.ndarray, " n"]
    green: Bool[np.ndarray, " n"]

    @property
    def any(self) -> Bool[np.ndarray, " n"]:
        return self.ripening | self.green


def fruit_colour_masks(rgb: Float[np.ndarray, "n 3"], round_surface: Optional[Bool[np.ndarray, " n"]] = None) -> FruitColourMasks:
    """Masks of the points whose colour (sRGB in [0, 1]) may be ripening or green fruit.

    ``round_surface``: points whose surface curves like a fruit's (:func:`round_surface_mask`); with it, a green
    point may be green fruit by its shape too -- any plant green (hue 100-140 deg, chroma >= 20) on a round
    surface -- since most of a green fruit is no lighter than the leaves around it (tuning cherry, seed 31: 30 %
    of its green fruit's points pass the lighter-green test, 69 % are round; 14 % of the other greens are round)."""
    lab = lab_of(rgb)
    hue, sat, lightness = hue_angle(lab), chroma(lab), lab[:, 0]
    ripening = (hue >= 15.0) & (hue < 95.0) & (sat >= 40.0) & (lightness >= 20.0)
    greenish = (hue >= 100.0) & (hue < 140.0) & (sat >= 20.0)
    # lighter than the plant's typical green (its leaves), under this cloud's light
    typical = float(np.median(lightness[greenish])) if greenish.any() else 45.0
    green = greenish & (hue < 131.0) & (sat >= 35.0) & (lightness >= np.clip(typical + GREEN_LIGHTER_BY, 35.0, 55.0))
    if round_surface is not None:
        green |= greenish & round_surface
    return FruitColourMasks(ripening=ripening, green=green)


ROUND_MIN_RATIO = 0.3


def round_surface_mask(k1: Float[np.ndarray, " n"], k2: Float[np.ndarray, " n"], smallest_radius: float,
                       largest_radius: float) -> Bool[np.ndarray, " n"]:
    """Points on a convex surface curved alike both ways, like a fruit's: principal curvatures
    (:func:`tomato_nerf.traits.curvature.principal_curvatures`) with ``k2 >= ROUND_MIN_RATIO k1 > 0`` and radii
    ``1 / k`` between the smallest and the largest fruit radius (a leaf is flat, a stem curved one way only)."""
    with np.errstate(invalid="ignore"):
        return (k1 > 0) & (k2 >= ROUND_MIN_RATIO * k1) & (k2 >= 1.0 / largest_radius) & (k1 <= 1.0 / smallest_radius)
