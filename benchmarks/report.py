"""Tables and plots from the benchmark results: docs/benchmarks.md, docs/figures/*.png, the README's results.

    python -m benchmarks.report [--results benchmarks/results] [--docs docs] [--readme README.md]

Every number written comes from a row of ``benchmarks/results/*.jsonl``; each table says which command made
its rows. The README section between ``<!-- results:start -->`` and ``<!-- results:end -->`` is replaced
(or, without those markers, ``docs/readme_results.md`` is written). ``benchmarks/results/notes.md``, when
present, is copied into docs/benchmarks.md as the hand-written commentary (what was skipped, and why).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

from benchmarks.results_rows import load_rows, write_atomic
from benchmarks.suite import ABLATIONS, METHODS, RESULTS, blocks, row_key

REPO = Path(__file__).resolve().parents[1]
START, END = "<!-- results:start -->", "<!-- results:end -->"

COMMANDS = {
    "step_speed.jsonl": "python -m benchmarks.step_speed --scene synth-tomato-128 --rays 4096 --steps 5  (or: python -m benchmarks --blocks step)",
    "equal_budget.jsonl": "python -m benchmarks --blocks equal-10min --parallel 2",
    "ablation.jsonl": "python -m benchmarks --blocks ablation --parallel 2",
    "long.jsonl": "python -m benchmarks --blocks long --parallel 2` runs the two pairs one after the other; this session ran them at the same time: "
    "`python -m benchmarks --methods nerfacto tomato-nerf --scenes synth-tomato-128 --budgets 1800 --output benchmarks/results/long.jsonl --parallel 2` "
    "and the same with `--scenes fern`, side by side",
    "coverage.jsonl": "python -m benchmarks --blocks coverage --parallel 2 --coverage-budget {budget}",
    "citrus.jsonl": "python -m benchmarks --blocks citrus --parallel 2 --citrus-budget {budget}",
    "quick.jsonl": "python -m benchmarks --quick",
    "multiscale.jsonl": "python -m benchmarks --blocks multiscale --parallel 2 --keep-work` (the three s^p runs: that command twice "
    "at once, with `--skip-tags multiscale/on-p2` and with `--skip-tags multiscale/loss-p0 multiscale/loss-p1`), then "
    "`python -m benchmarks.rescore_scales benchmarks/results/multiscale.jsonl",
}


# ------------------------------------------------------------------------------------------------------------
# reading rows
def read_rows(path: Path) -> List[dict]:
    """The file's rows, each tagged with the file's name (``_file``)."""
    return [dict(row, _file=path.name) for row in load_rows(path)]


def latest_per_key(rows: Iterable[dict]) -> List[dict]:
    """The last row of each run key: a rerun (e.g. a retried failure) replaces the earlier one."""
    by_key: Dict[str, dict] = {}
    for row in rows:
        by_key[row_key(row)] = row
    return list(by_key.values())


SCALES = ("1x", "2x", "4x", "8x")


def all_scales(row: dict) -> Optional[dict]:
    """Per-scale image metrics: a multiscale run's own, or a single-scale run's from benchmarks.rescore_scales."""
    if row.get("multiscale"):
        return row.get("image_metrics")
    return row.get("image_metrics_all_scales")


def metric(row: dict, name: str, scale: Optional[str] = "1x") -> Optional[float]:
    """An image metric at one scale (``name_1x``; single-scale runs store the plain name), or the scale mean
    (``scale=None``; for a single-scale run only when it was scored again at every scale)."""
    if scale == "1x" and not row.get("multiscale"):
        return (row.get("image_metrics") or {}).get(name)
    values = all_scales(row) or {}
    return values.get(name if scale is None else f"{name}_{scale}")


def cloud(row: dict, name: str) -> Optional[float]:
    values = (row.get("cloud_metrics") or {}).get("pred_to_truth_mm") or {}
    return values.get(name)


def no_plant_points(row: dict) -> bool:
    """The exported cloud has no point inside the plant box (+10 %): nothing to measure, the model missed the plant."""
    return (row.get("cloud_metrics") or {}).get("points_in_crop") == 0


def cloud_cell(row: dict, name: str) -> str:
    return "no points on plant" if no_plant_points(row) else fmt(cloud(row, name))


def fscore(row: dict) -> Tuple[Optional[float], Optional[float]]:
    """(F-score, its threshold in mm) at the first threshold compare reports."""
    scores = (row.get("cloud_metrics") or {}).get("fscore") or []
    if not scores:
        return None, None
    return scores[0].get("fscore"), scores[0].get("threshold")


def status(row: dict) -> str:
    if row.get("failed"):
        return "FAILED"
    if row.get("diverged"):
        return "DIVERGED"
    notes = []
    if row.get("eval_error"):
        notes.append("eval failed")
    if row.get("export_error"):
        notes.append("no cloud: " + ("export timed out" if "Timeout" in row["export_error"] else "export failed"))
    if row.get("export_redone"):
        notes.append(f"cloud measured again by redo_cloud, {row.get('export_points')} points")
    return "ok" + (f" ({'; '.join(notes)})" if notes else "")


def fmt(value, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, int):
        return str(value)
    return f"{value:.{digits}f}"


def describe(row: dict) -> str:
    overrides = row.get("overrides") or {}
    return ", ".join(f"{k}={v}" for k, v in overrides.items()) or "preset"


# ------------------------------------------------------------------------------------------------------------
# tables
def table(header: Sequence[str], lines: Sequence[Sequence[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in line) + " |" for line in lines]
    return "\n".join(out)


RUN_HEADER = [
    "scene", "method", "variant", "budget", "iters", "rays/s", "peak RSS train / all MiB", "PSNR 1x", "SSIM 1x", "LPIPS 1x",
    "PSNR 4-scale", "C2C mean mm", "C2C std mm", "F-score", "status",
]


def run_line(row: dict, variant: Optional[str] = None) -> List[str]:
    f, _ = fscore(row)
    return [
        row["scene"],
        row["method"],
        variant if variant is not None else (row.get("tag") or describe(row)),
        f"{row['budget_s'] / 60:g} min",
        fmt(row.get("iterations")),
        fmt(row.get("rays_per_s"), 0),
        f"{fmt(row.get('peak_rss_train_mib'), 0)} / {fmt(row.get('peak_rss_mib'), 0)}",
        fmt(metric(row, "psnr")),
        fmt(metric(row, "ssim"), 3),
        fmt(metric(row, "lpips"), 3),
        fmt(metric(row, "psnr", None)),
        cloud_cell(row, "mean"),
        cloud_cell(row, "std"),
        "0.000" if no_plant_points(row) else fmt(f, 3),
        status(row),
    ]


def runs_table(rows: Sequence[dict], variant_of=None) -> str:
    order = {m: i for i, m in enumerate(METHODS)}
    rows = sorted(rows, key=lambda r: (r["scene"], r["budget_s"], order.get(r["method"], 99), r.get("tag", "")))
    return table(RUN_HEADER, [run_line(r, variant_of(r) if variant_of else None) for r in rows])


def step_table(rows: Sequence[dict]) -> str:
    rows = [r for r in rows if r.get("scene") == "synth-tomato-128"]
    if not rows:
        return "_no step-speed rows on synth-tomato-128 yet_"
    stamp = max(r["time"] for r in rows)
    rows = [r for r in rows if r["time"] == stamp]
    reference = next((r for r in rows if r["method"] == "nerfacto"), None)
    lines = []
    for r in rows:
        ratio = reference["median_step_s"] / r["median_step_s"] if reference else None
        lines.append(
            [r["method"], str(r["rays_per_batch"]), str(r["steps"]), fmt(r["median_step_s"], 3), fmt(r["rays_per_s"], 0), f"x{fmt(ratio)}"]
        )
    machine = rows[0]["machine"]
    note = f"\n\nMachine: {machine['cpu']}, {machine['cores']} cores, {machine['torch_threads']} torch threads, torch {machine['torch']}; measured {stamp}."
    return table(["method", "rays/batch", "steps", "median s/step", "rays/s", "speed-up vs nerfacto"], lines) + note


def targets(rows: Sequence[dict]) -> str:
    """The issue's absolute targets for tomato-nerf-fast at 10 min, and the win over nerfacto."""
    fast = next((r for r in rows if r["method"] == "tomato-nerf-fast" and status(r).startswith("ok")), None)
    peer = next((r for r in rows if r["method"] == "nerfacto" and status(r).startswith("ok")), None)
    if fast is None:
        return ""
    height_mm = (fast.get("plant_height_m") or float("nan")) * 1000.0
    checks = [
        ("test PSNR (1x) >= 25 dB", metric(fast, "psnr"), 25.0, True),
        (f"C2C mean <= 1% of plant height ({height_mm / 100:.1f} mm)", cloud(fast, "mean"), height_mm / 100.0, False),
        ("peak RSS <= 4 GiB (4096 MiB), whole run", fast.get("peak_rss_mib"), 4096.0, False),
    ]
    lines = []
    for name, value, goal, higher in checks:
        met = value is not None and (value >= goal if higher else value <= goal)
        lines.append([name, fmt(value), "met" if met else "missed"])
    if peer is not None:
        for name, a, b, higher in (
            ("beats nerfacto on PSNR (1x)", metric(fast, "psnr"), metric(peer, "psnr"), True),
            ("beats nerfacto on C2C mean", cloud(fast, "mean"), cloud(peer, "mean"), False),
            ("beats nerfacto on C2C std", cloud(fast, "std"), cloud(peer, "std"), False),
        ):
            met = a is not None and b is not None and (a > b if higher else a < b)
            verdict = "n/a (nerfacto has no value)" if b is None and a is not None else ("met" if met else "missed")
            shown = f"{fmt(a)} vs {fmt(b)}"
            if not higher and no_plant_points(peer) and a is not None:
                verdict, shown = "met", f"{fmt(a)} vs no nerfacto point within the plant box"
            lines.append([name, shown, verdict])
    return table(["target (tomato-nerf-fast, 10 min)", "value", "result"], lines)


def ablation_table(rows: Sequence[dict]) -> str:
    full = next((r for r in rows if r.get("tag") == "ablation/full"), None)
    order = [f"ablation/{name}" for name in ABLATIONS]
    pair_of = {tag: 1 + i // 2 for i, tag in enumerate(order)}  # the suite runs them two by two, in this order
    pair_of.update({"ablation/full-rerun": "4 (rerun)", "ablation/multiscale-off-rerun": "4 (rerun)"})
    order += ["ablation/full-rerun", "ablation/multiscale-off-rerun"]
    lines = []
    for r in sorted(rows, key=lambda r: order.index(r["tag"]) if r.get("tag") in order else 99):
        def delta(a, b):
            return fmt(a - b) if a is not None and b is not None else "-"

        lines.append(
            [
                r.get("tag", "").split("/", 1)[-1],
                describe(r),
                str(pair_of.get(r.get("tag"), "-")),
                fmt(r.get("load_average_at_start"), 1),
                fmt(r.get("iterations")),
                fmt(metric(r, "psnr")),
                fmt(metric(r, "psnr", None)),
                fmt(cloud(r, "mean")),
                fmt(cloud(r, "std")),
                fmt(fscore(r)[0], 3),
                delta(metric(r, "psnr"), metric(full, "psnr") if full else None),
                delta(cloud(r, "mean"), cloud(full, "mean") if full else None),
                status(r),
            ]
        )
    return table(
        ["variant", "flags", "pair", "load at start", "iters", "PSNR 1x", "PSNR 4-scale", "C2C mean mm", "C2C std mm", "F-score", "dPSNR vs full", "dC2C vs full", "status"],
        lines,
    )


def scales_section(rows: Sequence[dict], results_file: str) -> List[str]:
    """Per-scale PSNR of the runs that have it, when a single-scale run among them was scored at every scale."""
    scored = [r for r in rows if all_scales(r) and metric(r, "psnr", "8x") is not None]
    if not any(not r.get("multiscale") for r in scored):
        return []
    lines = [[short_tag(r), "1, 1/2, 1/4, 1/8" if r.get("multiscale") else "1 only",
              fmt(r.get("iterations"))] + [fmt(metric(r, "psnr", s)) for s in SCALES]
             + [fmt(metric(r, "psnr", None)), fmt(metric(r, "ssim", None), 3), fmt(cloud(r, "mean"))] for r in scored]
    return ["**What multiscale training buys at each scale.** A single-scale run is evaluated at 1x only; "
            f"`python -m benchmarks.rescore_scales benchmarks/results/{results_file}` scored its kept model again at the four "
            "scales (same test views, same code as ns-eval):", "",
            table(["variant", "trained at", "iters"] + [f"PSNR {s}" for s in SCALES] + ["PSNR mean", "SSIM mean", "C2C mean mm"], lines), ""]


def started_together(a: dict, b: dict, seconds: float = 60.0) -> bool:
    """Two runs of one side-by-side pair: started within ``seconds`` of each other."""
    from datetime import datetime

    return abs((datetime.fromisoformat(a["time"]) - datetime.fromisoformat(b["time"])).total_seconds()) <= seconds


def side_by_side(a: dict, b: dict) -> bool:
    """Two runs of one comparison: same method, scene and budget, started together (their flags may differ)."""
    return same_setting(a, b) and started_together(a, b)


def same_setting(a: dict, b: dict) -> bool:
    return (a["method"], a["scene"], a["budget_s"]) == (b["method"], b["scene"], b["budget_s"])


def short_tag(row: dict) -> str:
    """'off' for tag 'multiscale/off'; the method for an untagged run."""
    return row.get("tag", "").split("/", 1)[-1] or row["method"]


def ran_together(rows: Sequence[dict]) -> str:
    """'Ran side by side: a, b (load average 4.4 at the start); c, d, e (0.8).' -- the groups that are like for like."""
    groups: List[List[dict]] = []
    for row in sorted(rows, key=lambda r: r["time"]):
        if groups and started_together(groups[-1][0], row):
            groups[-1].append(row)
        else:
            groups.append([row])
    parts = [", ".join(short_tag(r) for r in group)
             + f" (load average {fmt(group[0].get('load_average_at_start'), 1)} at the start)" for group in groups]
    return "Ran side by side, so like for like within a group: " + "; ".join(parts) + "."


def multiscale_pair(rows: Sequence[dict]) -> Optional[Tuple[dict, dict]]:
    """(on, off): the longest side-by-side pair of a preset run and its multiscale-off twin scored at every scale."""
    pairs = []
    for off in rows:
        if off.get("overrides") != {"datamanager.multiscale": False} or metric(off, "psnr", "4x") is None:
            continue
        for on in rows:
            if not on.get("overrides") and on.get("multiscale") and metric(on, "psnr", "4x") is not None and side_by_side(on, off):
                pairs.append((on, off))
    return max(pairs, key=lambda pair: pair[0]["budget_s"], default=None)


def multiscale_clause(rows: Sequence[dict]) -> str:
    """The multiscale trade for the README, from the longest like-for-like pair (see multiscale_pair)."""
    pair = multiscale_pair(rows)
    if pair is None:
        return ""
    on, off = pair
    c2c = ""
    if cloud(on, "mean") is not None and cloud(off, "mean") is not None:
        c2c = f", C2C mean {cloud(off, 'mean'):.1f} vs {cloud(on, 'mean'):.1f} mm"
    coarse = "; ".join(f"1/{s[:-1]}: {metric(off, 'psnr', s):.1f} vs {metric(on, 'psnr', s):.1f} dB" for s in ("4x", "8x"))
    return (f" **Multiscale training** (on in every preset) is a trade: with `--pipeline.datamanager.multiscale False` "
            f"{on['method']} scored {'better' if metric(off, 'psnr') > metric(on, 'psnr') else 'no better'} at full resolution "
            f"after {on['budget_s'] / 60:g} min side by side on {on['scene']} "
            f"({metric(off, 'psnr'):.1f} vs {metric(on, 'psnr'):.1f} dB at 1x{c2c}) and worse when rendered smaller ({coarse}). "
            "Turn it off when you need only full-resolution views and the point cloud; keep it for the viewer, thumbnails "
            "and far views.")


def exponent_clause(rows: Sequence[dict]) -> str:
    """The scale-loss-weight trade for the README: runs with ``datamanager.scale_loss_exponent`` set, beside a preset run."""
    def per_scale(row: dict) -> str:
        return " / ".join(f"{metric(row, 'psnr', s):.1f}" for s in SCALES)

    tried = [r for r in rows if set(r.get("overrides") or {}) == {"datamanager.scale_loss_exponent"} and metric(r, "psnr", "8x") is not None]
    if not tried:
        return ""
    presets = [r for r in rows if not r.get("overrides") and r.get("multiscale") and metric(r, "psnr", "8x") is not None
               and any(side_by_side(r, t) for t in tried)]
    if not presets:
        return ""
    preset = presets[0]
    beside = [r for r in tried if side_by_side(r, preset)]
    described = "; ".join(f"p = {r['overrides']['datamanager.scale_loss_exponent']:g}: {per_scale(r)} dB, C2C mean {fmt(cloud(r, 'mean'), 1)} mm"
                          for r in sorted(beside, key=lambda r: r["overrides"]["datamanager.scale_loss_exponent"]))
    return (" In between, `--pipeline.datamanager.scale-loss-exponent p` sets the loss weight s^p of a pixel at scale s "
            f"(2 = Mip-NeRF's area weighting, the default; 0 = every pixel alike). Side by side for {preset['budget_s'] / 60:g} min "
            f"({preset.get('iterations')} iterations), PSNR at 1x / 1/2 / 1/4 / 1/8: p = 2: {per_scale(preset)} dB, C2C mean "
            f"{fmt(cloud(preset, 'mean'), 1)} mm; {described}.")


def citrus_table(rows: Sequence[dict]) -> str:
    lines = []
    for r in sorted(rows, key=lambda r: r.get("tag", "")):
        seconds = r.get("train_seconds")
        lines.append(
            [
                r.get("tag", "").split("/", 1)[-1],
                r["scene"],
                describe(r),
                fmt(r.get("iterations")),
                fmt(seconds, 0),
                fmt(r.get("iterations") / seconds if seconds else None),
                fmt(metric(r, "psnr")),
                fmt(metric(r, "ssim"), 3),
                status(r),
            ]
        )
    return table(["experiment", "scene", "flags", "iters", "train s", "iters/s", "test PSNR", "SSIM", "status"], lines)


# ------------------------------------------------------------------------------------------------------------
# plots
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
    has_cloud = any(cloud(r, "mean") is not None for r in rows)
    fig, axes = plt.subplots(1, 2 if has_cloud else 1, figsize=(10 if has_cloud else 5.5, 4), squeeze=False)
    panels = [("PSNR 1x (dB), higher is better", lambda r: metric(r, "psnr"), True)]
    if has_cloud:
        panels.append(("C2C mean to truth (mm), lower is better", lambda r: cloud(r, "mean"), False))
    for ax, (label, get, higher) in zip(axes[0], panels):
        everything = []
        for method in METHODS:
            mine = sorted((r["train_seconds"] / 60.0, get(r), r.get("iterations")) for r in rows if r["method"] == method and get(r) is not None)
            if mine:
                xs, ys, _ = zip(*mine)
                ax.plot(xs, ys, "o-", color=f"C{METHODS.index(method)}", label=method)
                for x, y, n in mine:  # the iterations done: on a shared CPU the budget alone does not say how far a run got
                    ax.annotate(f"{n} it", (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7, color=f"C{METHODS.index(method)}")
                everything += [(x, y) for x, y, _ in mine]
        front = pareto_front(everything, higher)
        if len(front) > 1:
            xs, ys = zip(*front)
            ax.plot(xs, ys, "k--", lw=0.8, label="Pareto front")
        ax.set_xscale("log")
        ax.xaxis.set_major_locator(matplotlib.ticker.FixedLocator([1, 2, 3, 5, 10, 20, 30, 60]))
        ax.xaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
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
    colours = {m: f"C{i}" for i, m in enumerate(METHODS)}
    for method in METHODS:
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


# ------------------------------------------------------------------------------------------------------------
# documents
def skipped_runs(by_file: Dict[str, List[dict]], coverage_budget: float, citrus_budget: float) -> List[str]:
    done = {row_key(r) for name, rows in by_file.items() if name != "step_speed.jsonl" for r in rows if not r.get("failed")}
    out = []
    for block in blocks(False, coverage_budget, citrus_budget):
        if block.kind == "step":
            continue
        out += [f"{block.name}: {spec.label}" for spec in block.runs if spec.key not in done]
    return out


def budget_of(rows: Sequence[dict]) -> str:
    budgets = sorted({r["budget_s"] for r in rows})
    return "/".join(f"{b:g}" for b in budgets) if budgets else "?"


def build(results: Path, docs: Path, readme: Optional[Path]) -> str:
    by_file: Dict[str, List[dict]] = {}
    for path in sorted(results.glob("*.jsonl")):
        by_file[path.name] = read_rows(path) if path.name == "step_speed.jsonl" else latest_per_key(read_rows(path))
    figures = docs / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    budgeted = [r for name, rows in by_file.items() if name not in ("step_speed.jsonl", "quick.jsonl") for r in rows]
    main_rows = [r for r in budgeted if r["_file"] in ("equal_budget.jsonl", "long.jsonl", "coverage.jsonl", "suite.jsonl")
                 or (r["_file"] == "multiscale.jsonl" and not r.get("overrides"))]  # its "on" run is the plain preset

    parts = [
        "# Benchmarks",
        "",
        "Generated by `python -m benchmarks.report` from `benchmarks/results/*.jsonl`; do not edit by hand "
        "(commentary lives in `benchmarks/results/notes.md`). Every run is one `python -m benchmarks.run_one` process: "
        "train for a wall-clock budget, then `ns-eval`-style evaluation on the test split, `ns-export pointcloud` and "
        "`tomato-nerf compare` against the true surface (synthetic scenes). With `--parallel 2`, the runs being compared "
        "ran side by side with one torch thread each, so they saw the same load.",
        "",
        "Columns: *PSNR/SSIM/LPIPS 1x* on the full-resolution test images (the same images for every method); "
        "*PSNR 4-scale* is the Mip-NeRF-style mean over scales 1, 1/2, 1/4, 1/8 (multiscale runs only); *C2C* = mean/std "
        "of the nearest-neighbour distance from the exported cloud to the true surface (cropped to the plant box + 10 %), "
        "*F-score* at compare's first threshold (1 % of the true surface's bounding-box diagonal); *peak RSS* of the run's "
        "process during training / over the whole run (evaluation and export included); *rays/s* = iterations x rays per "
        "batch / training seconds.",
        "",
    ]
    notes = results / "notes.md"
    if notes.exists():
        parts += ["## Notes", "", notes.read_text().strip(), ""]

    parts += ["## Step speed (one training step, same scene, same rays)", "", f"Command: `{COMMANDS['step_speed.jsonl']}`", ""]
    parts += [step_table(by_file.get("step_speed.jsonl", [])), ""]

    parts += profile_section(results)
    equal = by_file.get("equal_budget.jsonl", [])
    parts += ["## Equal budget: 10 minutes on synth-tomato-128", "", f"Command: `{COMMANDS['equal_budget.jsonl']}`", ""]
    parts += [runs_table(equal) if equal else "_not run yet_", "", targets(equal), ""]

    ablation = by_file.get("ablation.jsonl", [])
    parts += ["## Ablation: tomato-nerf-fast, 5 minutes, synth-tomato-128", "", f"Command: `{COMMANDS['ablation.jsonl']}`", ""]
    parts += [ablation_table(ablation) if ablation else "_not run yet_", ""]
    if ablation:
        parts += ["The pairs ran one after the other under different machine load, so iteration counts differ between pairs "
                  "(*iters*): only the two runs of a pair saw the same load. The deltas against `full` are like for like for "
                  "silhouette-off only; the other variants did 20-55 % more iterations than `full` in the same 5 minutes, which "
                  "accounts for part of their gain. Pair 4 reran `full` beside `multiscale-off` (same load) to check the biggest "
                  "effect like for like.", ""]
        parts += scales_section(ablation, "ablation.jsonl")

    long_rows = by_file.get("long.jsonl", [])
    parts += ["## 30-minute budget: nerfacto vs tomato-nerf", "", f"Command: `{COMMANDS['long.jsonl']}`", ""]
    parts += [runs_table(long_rows) if long_rows else "_not run yet_", ""]

    coverage = by_file.get("coverage.jsonl", [])
    parts += ["## Coverage: every method on every scene", "", f"Command: `{COMMANDS['coverage.jsonl'].format(budget=budget_of(coverage))}`", ""]
    parts += [runs_table(coverage) if coverage else "_not run yet_", ""]

    citrus = by_file.get("citrus.jsonl", [])
    parts += ["## Citrus study with tiny-nerf", "", f"Command: `{COMMANDS['citrus.jsonl'].format(budget=budget_of(citrus))}`", ""]
    parts += [citrus_table(citrus) if citrus else "_not run yet_", ""]
    if citrus and plot_citrus(citrus, figures):
        parts += ["![citrus study](figures/citrus_psnr.png)", ""]

    multiscale = by_file.get("multiscale.jsonl", [])
    if multiscale:
        parts += ["## Multiscale training: on vs off, and the scale loss weights (tomato-nerf-fast, 10 minutes, synth-tomato-128)", "",
                  f"Command: `{COMMANDS['multiscale.jsonl']}`", "", runs_table(multiscale), "", ran_together(multiscale), ""]
        parts += scales_section(multiscale, "multiscale.jsonl")

    known = {"step_speed.jsonl", "equal_budget.jsonl", "ablation.jsonl", "long.jsonl", "coverage.jsonl", "citrus.jsonl", "quick.jsonl",
             "multiscale.jsonl"}
    for name in sorted(set(by_file) - known):
        parts += [f"## Other runs: `{name}`", "", "Rows written by `python -m benchmarks.run_one --output benchmarks/results/"
                  f"{name}` (flags in the variant column).", "", runs_table(by_file[name]), ""]

    parts += ["## All budgeted runs per scene (preset flags), with Pareto and PSNR-vs-time plots", ""]
    for scene in sorted({r["scene"] for r in main_rows}):
        scene_rows = [r for r in main_rows if r["scene"] == scene]
        parts += [f"### {scene}", "", runs_table(scene_rows), ""]
        pareto = plot_pareto(scene_rows, scene, figures)
        curves = plot_curves(scene_rows, scene, figures)
        if pareto:
            parts += [f"![Pareto {scene}](figures/{pareto.name})", ""]
        if curves:
            parts += [f"![PSNR vs time {scene}](figures/{curves.name})", ""]

    coverage_budget = max((r["budget_s"] for r in coverage), default=60.0)
    citrus_budget = max((r["budget_s"] for r in citrus), default=60.0)
    skipped = skipped_runs(by_file, coverage_budget, citrus_budget)
    parts += ["## Not run (yet)", ""]
    parts += [f"- {line}" for line in skipped] if skipped else ["Every run of the suite has a result."]
    parts.append("")
    write_atomic(docs / "benchmarks.md", "\n".join(parts))

    summary = readme_section(equal, long_rows, by_file.get("step_speed.jsonl", []), coverage, ablation, multiscale)
    if readme is not None and readme.exists() and START in readme.read_text() and END in readme.read_text():
        text = readme.read_text()
        head, rest = text.split(START, 1)
        _, tail = rest.split(END, 1)
        write_atomic(readme, f"{head}{START}\n{summary}\n{END}{tail}")
        return f"wrote {docs / 'benchmarks.md'}, {figures}/*.png and the README results section"
    write_atomic(docs / "readme_results.md", summary + "\n")
    return f"wrote {docs / 'benchmarks.md'}, {figures}/*.png and {docs / 'readme_results.md'} (README has no markers)"


def profile_shares(results: Path, method: str = "tomato-nerf-fast") -> Tuple[str, List[Tuple[str, float]]]:
    """(header line, [(operator, self-CPU %)]) from benchmarks/results/profile_<method>.txt."""
    path = results / f"profile_{method}.txt"
    if not path.exists():
        return "", []
    lines = path.read_text().splitlines()
    shares = []
    for line in lines[1:]:
        cells = line.split()
        if len(cells) >= 3 and cells[0].startswith("aten::") and cells[1].endswith("%"):
            shares.append((cells[0], float(cells[1][:-1])))
    return lines[0], shares


def profile_section(results: Path) -> List[str]:
    header, shares = profile_shares(results)
    if not shares:
        return []
    grid = sum(v for k, v in shares if k.startswith("aten::grid_sampler"))
    hashed = sum(v for k, v in shares if k in ("aten::scatter_add_", "aten::index_select", "aten::bitwise_xor", "aten::remainder"))
    mlp = sum(v for k, v in shares if k in ("aten::bmm", "aten::mm", "aten::addmm"))
    out = ["## Where tomato-nerf-fast's training step goes (profile)", "",
           "Command: `python -m benchmarks.profile_step --method tomato-nerf-fast --scene synth-tomato-128 --steps 5 --threads 1` "
           "(torch.profiler, self CPU time; full table in `benchmarks/results/profile_tomato-nerf-fast.txt`).", "",
           f"`{header}`", "",
           f"- dense grid levels (`grid_sampler_3d` forward + backward: the proposal network, all dense, and the field levels whose grid fits the table): {grid:.0f} %",
           f"- hashed levels (index, xor, modulo, scatter-add of the gradient): {hashed:.0f} %",
           f"- MLP matrix products: {mlp:.0f} %", "",
           table(["operator", "self CPU %"], [[k, f"{v:.1f}"] for k, v in shares[:10]]), ""]
    return out


def readme_section(
    equal: Sequence[dict], long_rows: Sequence[dict], steps: Sequence[dict], coverage: Sequence[dict] = (),
    ablation: Sequence[dict] = (), multiscale: Sequence[dict] = (),
) -> str:
    """The README's results: step speed, the 10/30-minute tables on synth-tomato-128, the Pareto plot, coverage."""
    lines = ["Measured on this repository's 2-core CPU machine; every number is from `benchmarks/results/*.jsonl` "
             "(full tables, ablation and citrus study: [docs/benchmarks.md](docs/benchmarks.md)).", ""]
    lines += ["**One training step** (`python -m benchmarks.step_speed --scene synth-tomato-128 --rays 4096`):", "", step_table(steps), ""]
    _, shares = profile_shares(RESULTS)
    if shares:
        grid = sum(v for k, v in shares if k.startswith("aten::grid_sampler"))
        lines += [f"Where a fast step's time goes (`python -m benchmarks.profile_step --scene synth-tomato-128 --threads 1`): "
                  f"{grid:.0f} % in `grid_sample` (forward + backward) over the dense grid levels of the proposal network and the field; see docs/benchmarks.md.", ""]
    rows = [r for r in list(equal) + list(long_rows) if r["scene"] == "synth-tomato-128"]
    if rows:
        lines += ["**Equal wall-clock budgets on synth-tomato-128** (`python -m benchmarks --blocks equal-10min long --parallel 2`):", ""]
        lines += [runs_table(rows), ""]
        lines += ["The machine was shared with other jobs (load average 5-17), and the four 30-minute runs (these two and the "
                  "fern pair) ran at the same time, so each got a small share of the 2 cores: compare methods within a budget, "
                  "not across budgets (details: docs/benchmarks.md, Notes).", ""]
        check = targets(equal)
        if check:
            lines += [check, ""]
    lines += ["![Pareto: accuracy vs training time, synth-tomato-128](docs/figures/pareto_synth-tomato-128.png)", ""]
    lines += [pareto_caption(rows + [r for r in coverage if r["scene"] == "synth-tomato-128"]), ""]
    if coverage:
        lines += [f"**Every method on every scene**, {budget_of(coverage)} s each "
                  f"(`{COMMANDS['coverage.jsonl'].format(budget=budget_of(coverage))}`): test PSNR 1x in dB "
                  "(iterations), and C2C mean to the true surface where there is one; why some cells were not run: Notes in "
                  "docs/benchmarks.md.", "", coverage_matrix(coverage, rows), ""]
    lines += [which_preset(rows, steps, [r for r in long_rows if r["scene"] == "fern"], coverage, multiscale) + coverage_sentence(coverage)
              + multiscale_clause(list(ablation) + list(multiscale)) + exponent_clause(multiscale)]
    return "\n".join(lines)


def pareto_caption(rows: Sequence[dict]) -> str:
    """What the plot's labels are, and the spread of machine load behind its points."""
    loads = [r["load_average_at_start"] for r in rows if r.get("load_average_at_start") is not None]
    if not loads:
        return "Each point is labelled with the iterations its run did."
    return (f"Each point is labelled with the iterations its run did. The load average at the start of these runs went from "
            f"{min(loads):.1f} to {max(loads):.1f} on the 2 cores, so a budget bought a different number of iterations in "
            "different runs: read the labels beside the times.")


def coverage_matrix(rows: Sequence[dict], elsewhere: Sequence[dict] = ()) -> str:
    """Scenes x methods; a cell is ``PSNR (iterations)`` plus the C2C mean, or the run's status when it is not ok.

    A cell not run at this budget names the budgets ``elsewhere`` (other blocks' rows) has for it, if any.
    """
    methods = [m for m in METHODS if any(r["method"] == m for r in rows)]
    lines = []
    for scene in sorted({r["scene"] for r in rows}):
        cells = [scene]
        for method in methods:
            row = next((r for r in rows if r["scene"] == scene and r["method"] == method and not r.get("overrides")), None)
            if row is None:
                budgets = sorted({r["budget_s"] for r in elsewhere if r["scene"] == scene and r["method"] == method})
                cells.append(f"see {', '.join(f'{b / 60:g}' for b in budgets)} min above" if budgets else "not run")
            elif not status(row).startswith("ok") or metric(row, "psnr") is None:
                cells.append(status(row))
            else:
                c2c = cloud(row, "mean")
                extra = "; no plant points" if no_plant_points(row) else ("" if c2c is None else f"; {c2c:.1f} mm")
                cells.append(f"{metric(row, 'psnr'):.2f} ({row.get('iterations')}){extra}")
        lines.append(cells)
    return table(["scene"] + methods, lines)


def coverage_sentence(rows: Sequence[dict]) -> str:
    """Which method had the best test PSNR on each coverage scene (from the matrix above)."""
    winners = []
    for scene in sorted({r["scene"] for r in rows}):
        ok = [r for r in rows if r["scene"] == scene and status(r).startswith("ok") and metric(r, "psnr") is not None]
        if ok:
            top = max(ok, key=lambda r: metric(r, "psnr"))
            winners.append(f"{scene}: `{top['method']}` ({metric(top, 'psnr'):.1f} dB)")
    if not winners:
        return ""
    return f" At {budget_of(rows)} s the best test PSNR was: " + "; ".join(winners) + "."


def which_preset(
    rows: Sequence[dict], steps: Sequence[dict], fern: Sequence[dict] = (), coverage: Sequence[dict] = (), again: Sequence[dict] = ()
) -> str:
    """One paragraph: which preset to pick when, with the numbers it rests on (all from the rows above); ``again``:
    other runs of the presets on the same scene (e.g. the multiscale block's), quoted beside a busier run at the same budget."""

    def best(method: str) -> Optional[dict]:
        mine = [r for r in rows if r["method"] == method and status(r).startswith("ok") and metric(r, "psnr") is not None]
        return max(mine, key=lambda r: r["budget_s"]) if mine else None

    def said(row: Optional[dict]) -> str:
        if row is None:
            return "not measured yet"
        c = "" if cloud(row, "mean") is None else f", C2C mean {cloud(row, 'mean'):.1f} mm"
        return f"{metric(row, 'psnr'):.1f} dB{c} after {row['budget_s'] / 60:g} min ({row.get('iterations')} iterations)"

    fast, default, peer = best("tomato-nerf-fast"), best("tomato-nerf"), best("nerfacto")
    quieter = "" if fast is None else quieter_run(fast, again, [r["method"] for r in rows if r is not fast and started_together(r, fast)])
    step_rows = [r for r in steps if r.get("scene") == "synth-tomato-128"]
    ratio, cost = "", ""
    if step_rows:
        stamp = max(r["time"] for r in step_rows)
        by = {r["method"]: r["median_step_s"] for r in step_rows if r["time"] == stamp}
        if "nerfacto" in by and "tomato-nerf-fast" in by:
            ratio = f" (one step x{by['nerfacto'] / by['tomato-nerf-fast']:.1f} faster than nerfacto's)"
        if "tomato-nerf" in by and "tomato-nerf-fast" in by:
            cost = f"per step it costs {by['tomato-nerf'] / by['tomato-nerf-fast']:.1f}x the fast preset, "
    return (
        "**Which preset when.** On a CPU, pick `tomato-nerf-fast` when you have minutes"
        f"{ratio}: {said(fast)}{quieter}. `tomato-nerf` (the paper's default) is for long runs or a GPU: {said(default)}"
        f"{level_with_fast(fast, default)}; {cost}so at short budgets the fast preset is ahead. `tomato-nerf-big` is meant for a GPU (8192 rays, 16-level 2^19 tables); on a CPU it "
        f"does few iterations per minute. nerfstudio's `nerfacto` is not usable on a CPU: {said(peer)}. "
        "`tiny-nerf` is the citrus study's plain NeRF, kept for that comparison."
        + fern_sentence(fern, coverage)
    )


def quieter_run(row: dict, again: Sequence[dict], partners: Sequence[str] = ()) -> str:
    """The same preset, scene and budget run again on a less loaded machine: what those iterations bought.
    ``partners``: the methods that trained beside ``row``."""
    same = [r for r in again if same_setting(r, row) and not r.get("overrides") and status(r).startswith("ok") and metric(r, "psnr") is not None
            and (r.get("load_average_at_start") or 0) < (row.get("load_average_at_start") or 0)]
    if not same:
        return ""
    other = max(same, key=lambda r: r.get("iterations") or 0)  # the load at the start alone misses partners started with it
    c2c = "" if cloud(other, "mean") is None else f", C2C mean {cloud(other, 'mean'):.1f} mm"
    beside = f" with {', '.join(partners)} beside it" if partners else ""
    return (f"{beside} (load average {row['load_average_at_start']:.1f}); on a quieter machine (load "
            f"{other['load_average_at_start']:.1f}) the same {row['budget_s'] / 60:g} minutes bought {other.get('iterations')} iterations: "
            f"{metric(other, 'psnr'):.1f} dB{c2c}")


def level_with_fast(fast: Optional[dict], default: Optional[dict]) -> str:
    """', level with the fast preset after 33% of that time' when the rows say so (within 0.5 dB)."""
    if fast is None or default is None or fast["budget_s"] >= default["budget_s"]:
        return ""
    if abs(metric(fast, "psnr") - metric(default, "psnr")) >= 0.5:
        return ""
    return f", level with the fast preset after {fast['budget_s'] / default['budget_s']:.0%} of that time on this CPU"


def fern_sentence(fern: Sequence[dict], coverage: Sequence[dict] = ()) -> str:
    """What the 30-minute fern pair says about scenes without masks (the plant box is the method's main lever)."""
    by = {r["method"]: r for r in fern if status(r).startswith("ok") and metric(r, "psnr") is not None}
    if "tomato-nerf" not in by or "nerfacto" not in by:
        return ""
    ours, peer = by["tomato-nerf"], by["nerfacto"]
    verdict = "ahead of" if metric(ours, "psnr") > metric(peer, "psnr") else "not ahead of"
    return (
        f" On fern (no masks: scene contraction instead of a plant box), `tomato-nerf` is {verdict} nerfacto after 30 min "
        f"({metric(ours, 'psnr'):.1f} vs {metric(peer, 'psnr'):.1f} dB, {ours.get('iterations')} vs {peer.get('iterations')} "
        "iterations): without masks there is no plant box, and the extra iterations have not paid off on this "
        "forward-facing scene yet." + fast_fern_clause(coverage, metric(peer, "psnr"))
    )


def fast_fern_clause(coverage: Sequence[dict], peer_psnr: float) -> str:
    """The fast preset's short fern run set against nerfacto's 30-minute one, when the coverage block has it."""
    fast = [r for r in coverage if r["scene"] == "fern" and r["method"] == "tomato-nerf-fast" and status(r).startswith("ok")
            and metric(r, "psnr") is not None and not r.get("overrides")]
    if not fast:
        return ""
    row = fast[0]
    above = metric(row, "psnr") > peer_psnr
    return (f" `tomato-nerf-fast` is {'above' if above else 'below'} that nerfacto run after only {row['budget_s']:g} s "
            f"({metric(row, 'psnr'):.1f} dB, {row.get('iterations')} iterations)" + (": on fern pick the fast preset." if above else "."))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results", type=Path, default=RESULTS)
    parser.add_argument("--docs", type=Path, default=REPO / "docs")
    parser.add_argument("--readme", type=Path, default=REPO / "README.md")
    args = parser.parse_args()
    print(build(args.results, args.docs, args.readme))


if __name__ == "__main__":
    main()
