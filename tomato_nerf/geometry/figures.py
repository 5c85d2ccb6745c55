"""Figures of a comparison: the error-coloured cloud from three views, and the distance histogram."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np
from jaxtyping import Float

from tomato_nerf.geometry.colouring import error_colormap

#: (title, horizontal axis, vertical axis, depth axis, its sign towards the viewer): right-handed orthographic
#: views from +z, -y and +x.
VIEWS = (("top (x-y)", 0, 1, 2, 1.0), ("front (x-z)", 0, 2, 1, -1.0), ("side (y-z)", 1, 2, 0, 1.0))
_AXIS_NAMES = "xyz"


def _subsample(n: int, max_points: int, seed: int = 0) -> np.ndarray:
    if n <= max_points:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, max_points, replace=False))


def plot_error_views(
    path: Path,
    points: Float[np.ndarray, "n 3"],
    distances: Float[np.ndarray, " n"],
    vmax: float,
    unit: str,
    max_points: int = 60_000,
    title: Optional[str] = None,
) -> None:
    """Three orthographic scatter views of the coloured cloud (nearest points drawn last) + a colour bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keep = _subsample(len(points), max_points)
    pts, dist = points[keep], distances[keep]
    cmap = error_colormap()
    marker = float(np.clip(20000.0 / max(len(pts), 1), 0.5, 8.0))
    figure, axes = plt.subplots(1, 3, figsize=(15, 5.2), constrained_layout=True)
    scatter = None
    for axis, (name, h, v, depth, towards_viewer) in zip(axes, VIEWS):
        order = np.argsort(towards_viewer * pts[:, depth])  # painter's order: points nearest the viewer last
        scatter = axis.scatter(
            pts[order, h], pts[order, v], c=dist[order], cmap=cmap, vmin=0.0, vmax=vmax, s=marker, linewidths=0
        )
        axis.set_title(name)
        axis.set_xlabel(_AXIS_NAMES[h])
        axis.set_ylabel(_AXIS_NAMES[v])
        axis.set_aspect("equal", adjustable="datalim")
    bar = figure.colorbar(scatter, ax=list(axes), shrink=0.85, extend="max")
    bar.set_label(f"distance to reference [{unit}]")
    figure.suptitle(title or "prediction coloured by distance to reference (green low, red high)")
    figure.savefig(path, dpi=110)
    plt.close(figure)


def plot_error_histogram(
    path: Path,
    pred_to_ref: Float[np.ndarray, " n"],
    ref_to_pred: Float[np.ndarray, " m"],
    vmax: float,
    unit: str,
    bins: int = 60,
) -> None:
    """Histogram of d(pred->ref) with bars in the error colours, d(ref->pred) as an outline; mean and p95 marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    upper = max(float(np.percentile(np.concatenate([pred_to_ref, ref_to_pred]), 99.5)), vmax, 1e-12)
    edges = np.linspace(0.0, upper, bins + 1)
    counts, _ = np.histogram(np.clip(pred_to_ref, 0, upper), bins=edges)
    centres = 0.5 * (edges[:-1] + edges[1:])
    cmap = error_colormap()
    figure, axis = plt.subplots(figsize=(8, 4.5), constrained_layout=True)
    axis.bar(centres, counts / max(len(pred_to_ref), 1), width=np.diff(edges), color=cmap(np.clip(centres / vmax, 0, 1)),
             label="prediction -> reference")
    reverse, _ = np.histogram(np.clip(ref_to_pred, 0, upper), bins=edges)
    axis.step(edges[:-1], reverse / max(len(ref_to_pred), 1), where="post", color="black", linewidth=1.0,
              label="reference -> prediction")
    for value, style, label in (
        (float(np.mean(pred_to_ref)), "--", "mean"),
        (float(np.percentile(pred_to_ref, 95)), ":", "p95"),
    ):
        axis.axvline(value, color="0.25", linestyle=style, linewidth=1.2, label=f"{label} (pred->ref) = {value:.4g}")
    axis.set_xlabel(f"cloud-to-cloud distance [{unit}] (last bin holds everything beyond)")
    axis.set_ylabel("fraction of points")
    axis.legend()
    figure.savefig(path, dpi=110)
    plt.close(figure)
