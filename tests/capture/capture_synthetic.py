"""Synthetic plant photos with known masks, for the capture tests (no renderer needed)."""

from __future__ import annotations

from typing import Tuple

import numpy as np
from skimage.draw import disk, ellipse, line_aa


def plant_photo(seed: int, size: Tuple[int, int] = (192, 256)) -> Tuple[np.ndarray, np.ndarray]:
    """(RGB float image in [0, 1], true plant mask): textured wall and soil, leaves, stems, red fruit.

    Leaves are ellipses in several greens (dark to yellowish), fruit are shaded red discs with a
    specular highlight, stems are 2-px green lines; the background mixes grey, beige and brown.
    """
    rng = np.random.default_rng(seed)
    h, w = size
    yy, xx = np.mgrid[0:h, 0:w] / max(h, w)
    wall = np.array([0.62, 0.60, 0.56]) + 0.08 * (xx - 0.5)[..., None]
    soil = np.array([0.36, 0.26, 0.18])
    horizon = int(h * rng.uniform(0.7, 0.8))
    image = np.where((np.arange(h) < horizon)[:, None, None], wall, soil)
    image = image + rng.normal(0, 0.03, (h, w, 1)) + rng.normal(0, 0.01, (h, w, 3))
    mask = np.zeros((h, w), dtype=bool)
    cx, cy = w * rng.uniform(0.4, 0.6), h * rng.uniform(0.4, 0.55)
    # stems first (leaves and fruit may cover them)
    for _ in range(6):
        x1, y1 = cx + rng.normal(0, w * 0.12), cy + rng.normal(0, h * 0.15)
        rr, cc, _ = line_aa(int(horizon - 2), int(cx), int(np.clip(y1, 0, h - 1)), int(np.clip(x1, 0, w - 1)))
        for offset in (0, 1):
            keep = (cc + offset < w)
            image[rr[keep], cc[keep] + offset] = (0.30, 0.45, 0.15)
            mask[rr[keep], cc[keep] + offset] = True
    greens = [(0.18, 0.42, 0.12), (0.30, 0.55, 0.18), (0.45, 0.62, 0.20), (0.12, 0.30, 0.10)]
    for _ in range(int(rng.integers(14, 22))):
        ry, rx = rng.uniform(0.04, 0.09) * h, rng.uniform(0.06, 0.12) * w
        y0, x0 = cy + rng.normal(0, h * 0.14), cx + rng.normal(0, w * 0.14)
        rr, cc = ellipse(y0, x0, ry, rx, shape=(h, w), rotation=rng.uniform(0, np.pi))
        colour = np.array(greens[rng.integers(len(greens))]) * rng.uniform(0.8, 1.2)
        image[rr, cc] = colour + rng.normal(0, 0.02, (len(rr), 3))
        mask[rr, cc] = True
    for _ in range(int(rng.integers(2, 5))):
        radius = rng.uniform(0.035, 0.06) * max(h, w)
        y0, x0 = cy + rng.normal(0, h * 0.12), cx + rng.normal(0, w * 0.12)
        rr, cc = disk((y0, x0), radius, shape=(h, w))
        shade = 1.0 - 0.5 * (np.hypot(rr - y0 + radius * 0.3, cc - x0 + radius * 0.3) / (1.3 * radius))
        image[rr, cc] = np.array([0.80, 0.10, 0.06]) * shade[:, None]
        hr, hc = disk((y0 - radius * 0.4, x0 - radius * 0.4), radius * 0.15, shape=(h, w))
        image[hr, hc] = (0.95, 0.80, 0.75)  # specular highlight, still fruit
        mask[rr, cc] = True
    return np.clip(image, 0, 1).astype(np.float32), mask


def mask_iou(predicted: np.ndarray, truth: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1 when both are empty)."""
    union = np.logical_or(predicted, truth).sum()
    return 1.0 if union == 0 else float(np.logical_and(predicted, truth).sum() / union)
