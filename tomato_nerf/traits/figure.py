"""traits.png: the plant from three sides (120 degrees apart), every fruit outlined and numbered, its diameter
and ripeness written beside it in the view it faces most, and a bar for the plant's height. With more than
``MAX_BESIDE`` fruit (a cherry plant) the labels would cover each other: the views carry the numbers and a list
beside them gives each number's diameter, ripeness and truss."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tomato_nerf.traits.measure import TraitsResult

AZIMUTHS_DEG = (0.0, 120.0, 240.0)
MAX_POINTS = 80_000
MAX_BESIDE = 20


def _view_axes(azimuth_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """(horizontal axis to the viewer's right, direction towards the viewer) of a side view, both horizontal."""
    t = np.radians(azimuth_deg)
    towards = np.array([np.cos(t), np.sin(t), 0.0])
    right = np.array([-np.sin(t), np.cos(t), 0.0])
    return right, towards


def plot_traits(path: Path, result: TraitsResult, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse

    units = result.scene.units
    points, colours = result.points, result.colours
    if len(points) > MAX_POINTS:
        keep = np.sort(np.random.default_rng(0).choice(len(points), MAX_POINTS, replace=False))
        points, colours = points[keep], colours[keep]
    axis_xy = 0.5 * (points[:, :2].min(axis=0) + points[:, :2].max(axis=0))
    centred = points - np.array([axis_xy[0], axis_xy[1], 0.0])
    height = result.shape.height
    size_unit, factor = units.small_unit, units.small_factor
    fruit_centres = np.array([f.spheroid.centre for f in result.fruit]).reshape(-1, 3) - np.array([*axis_xy, 0.0])
    facing = np.argmax(np.stack([fruit_centres @ _view_axes(a)[1] for a in AZIMUTHS_DEG], axis=1), axis=1) \
        if len(result.fruit) else np.zeros(0, dtype=int)
    beside = len(result.fruit) <= MAX_BESIDE

    def describe(fruit) -> str:
        diameter = 2 * fruit.spheroid.equatorial_radius
        size = f"{diameter * factor:.0f} {size_unit}" if units.metric else f"{diameter:.3g}"
        return f"{size}, {fruit.stage}"

    if beside:
        fig, axes = plt.subplots(1, 3, figsize=(16, 7.2), constrained_layout=True)
    else:
        fig, axes = plt.subplots(1, 4, figsize=(19, 7.2), constrained_layout=True, gridspec_kw={"width_ratios": [1, 1, 1, 0.5]})
        _fruit_list(axes[3], [f"{n:>3}  {describe(f)}  (truss {f.truss})" for n, f in enumerate(result.fruit, start=1)])
    for view, (ax, azimuth) in enumerate(zip(axes, AZIMUTHS_DEG)):
        right, towards = _view_axes(azimuth)
        u, depth = centred @ right, centred @ towards
        order = np.argsort(depth)  # far points first, near ones drawn over them
        ax.scatter(u[order], centred[order, 2], c=colours[order], s=0.6, linewidths=0, rasterized=True)
        for number, (fruit, centre) in enumerate(zip(result.fruit, fruit_centres), start=1):
            s = fruit.spheroid
            x, z = float(centre @ right), float(centre[2])
            ax.add_patch(Ellipse((x, z), 2.6 * s.equatorial_radius, 2.6 * s.polar_radius, fill=False, lw=0.9, ec="black"))
            if facing[number - 1] != view and not beside:
                continue  # each number once, in the view its fruit faces most
            text = f"{number}: {describe(fruit)}" if beside and facing[number - 1] == view else f"{number}"
            ax.annotate(text, (x + 1.3 * s.equatorial_radius, z + 0.6 * s.polar_radius), fontsize=7 if beside else 6,
                        color="black", bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.6))
        ax.set_aspect("equal")
        ax.set_title(f"from azimuth {azimuth:.0f} deg")
        ax.set_xlabel(f"horizontal ({units.length_unit})")
        lo, hi = u.min(), u.max()
        bar = lo - 0.08 * (hi - lo)
        ax.plot([bar, bar], [0.0, height], color="tab:blue", lw=3)
        ax.plot([bar - 0.015 * (hi - lo), bar + 0.015 * (hi - lo)], [height, height], color="tab:blue", lw=2)
        label = f"{height:.3f} m" if units.metric else f"{height:.3g} (relative units)"
        ax.text(bar, height * 1.02, f"height {label}", color="tab:blue", fontsize=9, ha="left")
        ax.set_xlim(bar - 0.05 * (hi - lo), hi + 0.12 * (hi - lo))
        ax.set_ylim(-0.02 * height, height * 1.08)
        if view == 0:
            ax.set_ylabel(f"height above the ground ({units.length_unit})")
    fig.suptitle(title, fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fruit_list(ax, lines: list[str]) -> None:
    """The fruit list panel: one line per fruit, in columns of at most 50."""
    ax.axis("off")
    ax.set_title("fruit: diameter, USDA stage", fontsize=9)
    per_column = 50
    for column in range(0, len(lines), per_column):
        ax.text(column // per_column * 0.5, 1.0, "\n".join(lines[column : column + per_column]), family="monospace",
                fontsize=6.5 if len(lines) <= per_column else 5.5, va="top", transform=ax.transAxes)
