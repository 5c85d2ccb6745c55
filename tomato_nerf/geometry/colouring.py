"""Error colours as in the paper's Fig. 10 (CloudCompare): green = low error, yellow, orange, red = high."""

from __future__ import annotations

from typing import Optional

import numpy as np
from jaxtyping import Float

#: (position in [0, 1], RGB) stops of the error colour ramp.
ERROR_RAMP = (
    (0.00, (0.00, 0.50, 0.15)),  # dark green
    (0.35, (0.45, 0.80, 0.20)),  # light green
    (0.60, (1.00, 0.85, 0.10)),  # yellow
    (0.80, (1.00, 0.50, 0.05)),  # orange
    (1.00, (0.85, 0.10, 0.10)),  # red
)


def error_colormap():
    """The ramp as a matplotlib colormap (for figures and colour bars)."""
    from matplotlib.colors import LinearSegmentedColormap

    return LinearSegmentedColormap.from_list("tomato_error", [(pos, rgb) for pos, rgb in ERROR_RAMP])


def colour_scale_max(distances: Float[np.ndarray, " n"], max_value: Optional[float] = None, percentile: float = 95.0) -> float:
    """Distance mapped to red: ``max_value`` if given, else the ``percentile`` of the distances (>0)."""
    if max_value is not None:
        return float(max_value)
    vmax = float(np.percentile(distances, percentile)) if len(distances) else 0.0
    return vmax if vmax > 0 else 1.0


def error_colours(distances: Float[np.ndarray, " n"], vmax: float) -> Float[np.ndarray, "n 3"]:
    """RGB in [0, 1] for each distance: linear interpolation of :data:`ERROR_RAMP` on d / vmax clipped to [0, 1]."""
    t = np.clip(np.asarray(distances, dtype=np.float64) / vmax, 0.0, 1.0)
    positions = np.array([pos for pos, _ in ERROR_RAMP])
    stops = np.array([rgb for _, rgb in ERROR_RAMP])
    return np.stack([np.interp(t, positions, stops[:, c]) for c in range(3)], axis=1)
