"""Which points may be fruit, by colour (CIELAB, scikit-image): ripening fruit and green fruit apart.

Ripening fruit are saturated warm colours, which leaves and stems never are (a terracotta pot partly is: the shape
tests in :mod:`.fruit` reject it). Green fruit are plant green lighter than the plant's median green, so leaf
veins and sunlit stems pass too and only round clusters are kept (:mod:`.fruit`); with the cloud's normals, any
plant green on a round surface as well (:func:`round_surface_mask`): a green fruit's shaded side is as dark as a
leaf. The thresholds: :class:`~tomato_nerf.traits.options.SegmentationOptions`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np
from jaxtyping import Bool, Float

from tomato_nerf.traits.options import SegmentationOptions, fmt_number
from tomato_nerf.traits.ripeness import chroma, hue_angle, lab_of


@dataclass(frozen=True)
class FruitColourMasks:
    ripening: Bool[np.ndarray, " n"]
    green: Bool[np.ndarray, " n"]

    @property
    def any(self) -> Bool[np.ndarray, " n"]:
        return self.ripening | self.green


def fruit_colour_masks(rgb: Float[np.ndarray, "n 3"], round_surface: Optional[Bool[np.ndarray, " n"]] = None,
                       options: SegmentationOptions = SegmentationOptions()) -> FruitColourMasks:
    """Masks of the points whose colour (sRGB in [0, 1]) may be ripening or green fruit.

    ``round_surface``: points whose surface curves like a fruit's (:func:`round_surface_mask`); with it, any plant
    green on a round surface may be green fruit too, since most of a green fruit is no lighter than its leaves."""
    o = options
    lab = lab_of(rgb)
    hue, sat, lightness = hue_angle(lab), chroma(lab), lab[:, 0]
    ripening = ((hue >= o.ripening_hue[0]) & (hue < o.ripening_hue[1]) & (sat >= o.ripening_min_chroma)
                & (lightness >= o.ripening_min_lightness))
    greenish = (hue >= o.plant_green_hue[0]) & (hue < o.plant_green_hue[1]) & (sat >= o.plant_green_min_chroma)
    # lighter than the plant's typical green (its leaves), under this cloud's light
    typical = float(np.median(lightness[greenish])) if greenish.any() else o.default_green_lightness
    lightest = np.clip(typical + o.green_lighter_by, *o.green_lightness_clip)
    green = greenish & (hue < o.green_fruit_max_hue) & (sat >= o.green_fruit_min_chroma) & (lightness >= lightest)
    if round_surface is not None:
        green |= greenish & round_surface
    return FruitColourMasks(ripening=ripening, green=green)


def round_surface_mask(k1: Float[np.ndarray, " n"], k2: Float[np.ndarray, " n"], smallest_radius: float,
                       largest_radius: float, min_ratio: float = SegmentationOptions.round_min_ratio
                       ) -> Bool[np.ndarray, " n"]:
    """Points on a convex surface curved alike both ways, like a fruit's: principal curvatures
    (:func:`tomato_nerf.traits.curvature.principal_curvatures`) with ``k2 >= min_ratio k1 > 0`` and radii
    ``1 / k`` between the smallest and the largest fruit radius (a leaf is flat, a stem curved one way only)."""
    with np.errstate(invalid="ignore"):
        return (k1 > 0) & (k2 >= min_ratio * k1) & (k2 >= 1.0 / largest_radius) & (k1 <= 1.0 / smallest_radius)


def segmentation_method(options: SegmentationOptions) -> str:
    """The colour and shape rules of ``options``, for traits.json."""
    o, n = options, fmt_number
    ripe, green, (low, high) = o.ripening_hue, o.plant_green_hue, o.green_lightness_clip
    return (
        f"colour segmentation in CIELAB (scikit-image): ripening fruit = hue {n(ripe[0])}-{n(ripe[1])} deg, "
        f"chroma >= {n(o.ripening_min_chroma)}, L* >= {n(o.ripening_min_lightness)}; green fruit = hue "
        f"{n(green[0])}-{n(o.green_fruit_max_hue)} deg, chroma >= {n(o.green_fruit_min_chroma)}, L* >= the plant's "
        f"median green + {n(o.green_lighter_by)} ({n(low)}-{n(high)}), or (with the cloud's normals) any plant green "
        f"(hue {n(green[0])}-{n(green[1])}, chroma >= {n(o.plant_green_min_chroma)}) on a round surface (principal "
        f"curvatures over {o.curvature_neighbours} neighbours of one sign, k2 >= {n(o.round_min_ratio)} k1, radii "
        "within fruit sizes)"
    )
