"""Fruit colour in CIELAB and the USDA tomato colour stages (green, breakers, turning, pink, light red, red).

USDA (United States Standards for Grades of Fresh Tomatoes) defines the stages by the share of the surface that
has turned from green; from a point cloud we read the same change as the CIELAB hue angle
``h_ab = atan2(b*, a*)``, which falls from ~120 degrees (green) to ~40 degrees (red) as a tomato ripens and does
not change when the light is brighter or dimmer (scaling linear RGB scales a* and b* alike). The stage
boundaries below are ours, at the midpoints between typical hue angles of the stages.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

#: (lowest hue angle in degrees, stage), from green down to red: a fruit is the first stage whose bound it reaches.
USDA_HUE_BOUNDS: tuple[tuple[float, str], ...] = (
    (108.0, "green"),
    (93.0, "breakers"),
    (76.0, "turning"),
    (60.0, "pink"),
    (48.0, "light red"),
    (-180.0, "red"),
)
USDA_STAGES: tuple[str, ...] = tuple(stage for _, stage in USDA_HUE_BOUNDS)
HUE_METHOD = (
    "USDA colour stage from the median CIELAB hue angle h_ab of the fruit's points (scikit-image rgb2lab, D65); "
    "stage bounds (deg): " + " > ".join(f"{stage} >= {bound:g}" for bound, stage in USDA_HUE_BOUNDS[:-1])
    + f" > {USDA_HUE_BOUNDS[-1][1]}"
)


def lab_of(rgb: Float[np.ndarray, "n 3"]) -> Float[np.ndarray, "n 3"]:
    """CIELAB (D65) of sRGB colours in [0, 1] (scikit-image)."""
    from skimage.color import rgb2lab

    rgb = np.clip(np.asarray(rgb, dtype=np.float64), 0.0, 1.0)
    return rgb2lab(rgb.reshape(-1, 1, 3)).reshape(-1, 3)


def hue_angle(lab: Float[np.ndarray, "n 3"]) -> Float[np.ndarray, " n"]:
    """CIELAB hue angle ``atan2(b*, a*)`` in degrees, in (-180, 180]."""
    return np.degrees(np.arctan2(lab[:, 2], lab[:, 1]))


def chroma(lab: Float[np.ndarray, "n 3"]) -> Float[np.ndarray, " n"]:
    """CIELAB chroma ``sqrt(a*^2 + b*^2)``."""
    return np.hypot(lab[:, 1], lab[:, 2])


def usda_stage(hue_deg: float) -> str:
    """The USDA stage of a fruit whose (median) hue angle is ``hue_deg`` (see :data:`USDA_HUE_BOUNDS`)."""
    for bound, stage in USDA_HUE_BOUNDS:
        if hue_deg >= bound:
            return stage
    return USDA_HUE_BOUNDS[-1][1]


def median_hue(rgb: Float[np.ndarray, "n 3"]) -> float:
    """Median hue angle of a fruit's colours, taken as a circular median around their mean direction."""
    lab = lab_of(rgb)
    mean = np.degrees(np.arctan2(lab[:, 2].mean(), lab[:, 1].mean()))
    offset = (hue_angle(lab) - mean + 180.0) % 360.0 - 180.0
    return float((mean + np.median(offset) + 180.0) % 360.0 - 180.0)
