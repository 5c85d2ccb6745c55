"""The report's plots (matplotlib, Agg): Pareto fronts, PSNR against training time, the citrus study's curves."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional, Sequence, Tuple

from benchmarks.rows import cloud, metric, status
from benchmarks.suite import methods as suite_methods


def pareto_front(points: Sequence[Tuple[float, float]], higher_is_better: bool) -> List[Tuple[float, float]]:
    """Points not beaten by another that is at most as slow and better (sorted by time; of equal times, the best)."""
    front, best = [], None
    for t, v in sorted(points, key=lambda p: (p[0], -p[1] if higher_is_better else p[1])):
        if best is None or (v > best if higher_is_better else v < best):
            front.append((t, v))
            best = v
    return front


def plot_pareto(rows: Sequence[dict], scene: str, out: Path) -> Optional[Path]:
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in rows if r["scene"] == scene and status(r).startswith("ok") and not r.get("overrides")]
    if not rows:
        return None
    known = suite_methods()
    has_cloud = any(cloud(r, "mean") is not None for r in rows)
    has_plant = any(metric(r, "psnr_plant") is not None for r in rows)
    panels = [("PSNR 1x (dB), higher is better", lambda r: metric(r, "psnr"), True)]
    if has_plant:  # a near background is most of an image: the plant's own pixels, apart
        panels.append(("plant-pixel PSNR 1x (dB), higher is better", lambda r: metric(r, "psnr_plant"), True))
    if has_cloud:
        panels.append(("C2C mean to truth (mm), lower is better", lambda r: cloud(r, "mean"), False))
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 4), squeeze=False)
    for ax, (label, get, higher) in zip(axes[0], panels):
        everything = []
        for method in known:
            mine = sorted((r["train_seconds"] / 60.0, get(r), r.get("iterations")) for r in rows if r["method"] == method and get(r) is not None)
            if mine:
                xs, ys, _ = zip(*mine)
                ax.plot(xs, ys, "o-", color=f"C{known.index(method)}", label=method)
                for x, y, n in mine:  # the iterations done: on a shared CPU the budget alone does not say how far a run got
                    ax.annotate(f"{n} it", (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7, color=f"C{known.index(method)}")
                everything += [(x, y) for x, y, _ in mine]
        front = pareto_front(everything, higher)
        if len(front) > 1:
            xs, ys = zip(*front)
            ax.plot(xs, ys, "k--", lw=0.8, label="Pareto front")
        ax.set_xscale("log")
        ax.xaxis.set_major_locator(matplotlib.ticker.FixedLocator([1, 2, 3, 5, 10, 20, 30, 60]))
        ax.xaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        low, high = ax.get_xlim()
        if high < 1.5 * low:  # equal budgets only: widen so the budget's tick shows
            ax.set_xlim(low / 1.5, high * 1.5)
        ax.set_xlabel("training time (min, log)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        values = [y for _, y in everything if y and y > 0]
        if not higher and values and max(values) > 4 * min(values):  # C2C spans decades (an untrained run's cloud is far off)
            ax.set_yscale("log")
            ax.yaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
            ax.yaxis.set_minor_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    axes[0][0].legend(fontsize=8)
    fig.suptitle(f"{scene}: accuracy vs training time (this CPU)")
    fig.tight_layout()
    path = out / f"pareto_{scene}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_curves(rows: Sequence[dict], scene: str, out: Path) -> Optional[Path]:
    """Training-batch PSNR against wall time (from each run's train_curve) + test PSNR at the end of runs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in rows if r["scene"] == scene and status(r).startswith("ok") and not r.get("overrides") and r.get("train_curve")]
    if not rows:
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4))
    known = suite_methods()
    colours = {m: f"C{i}" for i, m in enumerate(known)}
    for method in known:
        mine = sorted((r for r in rows if r["method"] == method), key=lambda r: r["budget_s"])
        if not mine:
            continue
        longest = mine[-1]
        curve = [p for p in longest["train_curve"] if p.get("train_psnr") is not None]
        if curve:
            ax.plot([p["t"] / 60 for p in curve], [p["train_psnr"] for p in curve], "-", color=colours[method], alpha=0.6, lw=1,
                    label=f"{method} (train batch)")
        tests = [(r["train_seconds"] / 60, metric(r, "psnr")) for r in mine if metric(r, "psnr") is not None]
        if tests:
            xs, ys = zip(*tests)
            ax.plot(xs, ys, "s", color=colours[method], ms=7, label=f"{method} (test, end of run)")
    ax.set_xlabel("training time (min)")
    ax.set_ylabel("PSNR (dB)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"{scene}: PSNR vs time")
    fig.tight_layout()
    path = out / f"psnr_vs_time_{scene}.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def scene_family(scene: str) -> str:
    """The scene a citrus variant belongs to: lego-100-train25 and lego-200 are both lego."""
    return scene.split("-", 1)[0] if scene.startswith("lego") else scene


def plot_citrus(rows: Sequence[dict], out: Path) -> Optional[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in rows if status(r).startswith("ok") and r.get("train_curve")]
    if not rows:
        return None
    families = sorted({scene_family(r["scene"]) for r in rows})
    fig, axes = plt.subplots(len(families), 2, figsize=(11, 4 * len(families)), squeeze=False)
    for family, (by_step, by_time) in zip(families, axes):
        for r in sorted((r for r in rows if scene_family(r["scene"]) == family), key=lambda r: r.get("tag", "")):
            curve = [p for p in r["train_curve"] if p.get("train_psnr") is not None]
            name = r.get("tag", "").split("/", 1)[-1]
            line = by_step.plot([p["step"] for p in curve], [p["train_psnr"] for p in curve], lw=1, label=name)[0]
            by_time.plot([p["t"] / 60 for p in curve], [p["train_psnr"] for p in curve], lw=1, color=line.get_color(), label=name)
            if metric(r, "psnr") is not None:
                by_step.plot([r["iterations"]], [metric(r, "psnr")], "s", color=line.get_color())
                by_time.plot([r["train_seconds"] / 60], [metric(r, "psnr")], "s", color=line.get_color())
        by_step.set_xlabel("iterations")
        by_time.set_xlabel("training time (min)")
        for ax in (by_step, by_time):
            ax.set_title(family)
            ax.set_ylabel("PSNR (dB): lines train batch, squares test")
            ax.grid(alpha=0.3)
        by_time.legend(fontsize=7)
    fig.suptitle("citrus study with tiny-nerf")
    fig.tight_layout()
    path = out / "citrus_psnr.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
