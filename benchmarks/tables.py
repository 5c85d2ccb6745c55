"""Markdown tables from benchmark rows: runs, step speed, targets, ablation, per-scale PSNR, citrus, coverage, profile,
traits, the chain and the chain to traits."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional, Sequence, Tuple

from benchmarks.rows import (
    SCALES, all_scales, cloud, cloud_cell, describe, fmt, fscore, metric, no_plant_points, short_tag, started_together, status,
)
from benchmarks.suite import methods, tags_of


def table(header: Sequence[str], lines: Sequence[Sequence[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in line) + " |" for line in lines]
    return "\n".join(out)


RUN_HEADER = [
    "scene", "method", "variant", "budget", "iters", "rays/s", "peak RSS train / all MiB", "PSNR 1x", "PSNR plant / bg 1x",
    "SSIM 1x", "LPIPS 1x", "PSNR 4-scale", "C2C mean mm", "C2C std mm", "F-score", "status",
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
        f"{fmt(metric(row, 'psnr_plant'))} / {fmt(metric(row, 'psnr_background'))}",
        fmt(metric(row, "ssim"), 3),
        fmt(metric(row, "lpips"), 3),
        fmt(metric(row, "psnr", None)),
        cloud_cell(row, "mean"),
        cloud_cell(row, "std"),
        "0.000" if no_plant_points(row) else fmt(f, 3),
        status(row),
    ]


def runs_table(rows: Sequence[dict], variant_of=None) -> str:
    order = {m: i for i, m in enumerate(methods())}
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
    order, pair_of = ablation_pairs()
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


RERUNS = ("ablation/full-rerun", "ablation/multiscale-off-rerun")  # a pair run again beside each other, after the block


def ablation_pairs() -> Tuple[List[str], dict]:
    """(tags in table order, tag -> pair): the suite runs the block two by two in its order; the reruns come last."""
    order = tags_of("ablation")
    pair_of = {tag: 1 + i // 2 for i, tag in enumerate(order)}
    rerun = f"{1 + (len(order) - 1) // 2 + 1} (rerun)"
    pair_of.update({tag: rerun for tag in RERUNS})
    return order + list(RERUNS), pair_of


def ablation_note(rows: Sequence[dict]) -> str:
    """Which deltas against ``full`` are like for like, and how many more iterations the others did (from the rows)."""
    full = next((r for r in rows if r.get("tag") == "ablation/full"), None)
    if full is None or not full.get("iterations"):
        return ""
    _, pair_of = ablation_pairs()
    variants = [r for r in rows if r.get("tag") in pair_of and r.get("tag") not in RERUNS and r is not full]
    beside = [r for r in variants if started_together(r, full)]
    others = [100.0 * (r["iterations"] / full["iterations"] - 1.0) for r in variants if r not in beside and r.get("iterations")]
    text = ("The pairs ran one after the other under different machine load, so iteration counts differ between pairs "
            "(*iters*): only the two runs of a pair saw the same load. The deltas against `full` are like for like for "
            f"{', '.join(short_tag(r) for r in beside) or 'no variant'} only")
    if others:
        text += (f"; the other variants did {min(others):.0f}-{max(others):.0f} % more iterations than `full` in the same "
                 f"{full['budget_s'] / 60:g} minutes, which accounts for part of their gain")
    reruns = [r for r in rows if r.get("tag") in RERUNS]
    if len(reruns) == 2:
        a, b = (short_tag(r).replace("-rerun", "") for r in sorted(reruns, key=lambda r: RERUNS.index(r["tag"])))
        text += (f". Pair {pair_of[RERUNS[0]].split()[0]} reran `{a}` beside `{b}` (same load) to check the biggest effect "
                 "like for like")
    return text + "."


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


def coverage_matrix(rows: Sequence[dict], elsewhere: Sequence[dict] = ()) -> str:
    """Scenes x methods; a cell is ``PSNR (iterations)`` plus the C2C mean, or the run's status when it is not ok.

    A cell not run at this budget names the budgets ``elsewhere`` (other blocks' rows) has for it, if any.
    """
    shown = [m for m in methods() if any(r["method"] == m for r in rows)]
    lines = []
    for scene in sorted({r["scene"] for r in rows}):
        cells = [scene]
        for method in shown:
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
    return table(["scene"] + shown, lines)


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


TRAITS_HEADER = [
    "scene", "budget", "iters", "PSNR 1x full / plant", "C2C mean mm", "fruit true / found / matched", "precision",
    "recall", "F1", "median diameter error eq. / polar", "height error", "load at start",
]


def traits_table(rows: Sequence[dict]) -> str:
    """One line per traits-block run: the image and cloud numbers, then the traits against the synth truth."""

    def line(row: dict) -> List[str]:
        traits = row.get("traits") or {}
        traits = traits.get("against_truth", traits)  # rows written before the scores were flattened
        if "error" in traits or not traits:
            scored = [traits.get("error", "no traits (export failed?)")[:80]] + ["–"] * 6
        else:
            def percent(key: str) -> str:
                value = traits.get(key)
                return "–" if value is None else f"{100 * value:.1f} %"

            scored = [
                f"{traits['true_count']} / {traits['found_count']} / {traits['matched']}",
                fmt(traits["precision"], 2), fmt(traits["recall"], 2), fmt(traits["f1"], 2),
                f"{percent('median_equatorial_diameter_error')} / {percent('median_polar_diameter_error')}",
                percent("height_error"),
            ]
        return [
            row["scene"], f"{row['budget_s'] / 60:g} min", fmt(row.get("iterations")),
            f"{fmt(metric(row, 'psnr'))} / {fmt(metric(row, 'psnr_plant'))}", cloud_cell(row, "mean"), *scored,
            fmt(row.get("load_average_at_start"), 2),
        ]

    rows = sorted(rows, key=lambda r: (r["scene"], r["budget_s"]))
    return table(TRAITS_HEADER, [line(r) for r in rows])


CHAIN_HEADER = [
    "capture", "registered", "views within 1 deg / 1 %", "rotation err median", "mask IoU mean / min", "iters",
    "PSNR 1x full / plant", "C2C mean mm", "C2C / plant height", "F-score",
]


def chain_table(rows: Sequence[dict]) -> str:
    """One line per chain-block run: process-data's poses and masks against the truth, then what training on
    them gave (the cloud mapped into the truth's frame by the camera-centre similarity)."""

    def line(row: dict) -> List[str]:
        capture = row.get("capture") or {}
        mean = cloud(row, "mean")
        height = row.get("plant_height_m")
        share = "–" if mean is None or not height else f"{mean / (10 * height):.2f} %"
        f, _ = fscore(row)
        return [
            row["scene"], f"{capture.get('registered', '–')} / {capture.get('expected', '–')}",
            "–" if capture.get("fraction_ok") is None else f"{100 * capture['fraction_ok']:.0f} %",
            "–" if capture.get("rotation_deg_median") is None else f"{capture['rotation_deg_median']:.2f} deg",
            f"{fmt(capture.get('mask_iou_mean'), 3)} / {fmt(capture.get('mask_iou_min'), 3)}",
            fmt(row.get("iterations")), f"{fmt(metric(row, 'psnr'))} / {fmt(metric(row, 'psnr_plant'))}",
            cloud_cell(row, "mean"), share, fmt(f, 3),
        ]

    return table(CHAIN_HEADER, [line(r) for r in sorted(rows, key=lambda r: r["scene"])])


CHAIN_TRAITS_TARGETS = {"fruit_count": 1, "median_diameter_error": 0.08, "height_error": 0.02, "scale_error": 0.01}
"""Issue 26's bounds on the chain to traits: found fruit within 1 of the true count, median equatorial diameter error,
height error and |marker scale error| at most these (relative)."""

CHAIN_TRAITS_HEADER = [
    "capture", "iters", "PSNR 1x full / plant", "C2C mean mm", "fruit true / found / matched",
    "median diameter error eq. / polar", "height error", "marker scale error", "issue 26 bounds missed",
]


def chain_traits_misses(traits: dict, scale_error: Optional[float]) -> List[str]:
    """The issue 26 bounds (:data:`CHAIN_TRAITS_TARGETS`) a chain-traits row misses; an unknown value misses."""
    bound = CHAIN_TRAITS_TARGETS
    misses = []
    if traits.get("found_count") is None or abs(traits["found_count"] - traits["true_count"]) > bound["fruit_count"]:
        misses.append("count")
    if traits.get("median_equatorial_diameter_error") is None or traits["median_equatorial_diameter_error"] > bound["median_diameter_error"]:
        misses.append("diameter")
    if traits.get("height_error") is None or traits["height_error"] > bound["height_error"]:
        misses.append("height")
    if scale_error is None or abs(scale_error) > bound["scale_error"]:
        misses.append("scale")
    return misses


def chain_traits_table(rows: Sequence[dict]) -> str:
    """One line per chain-traits run: training on process-data's poses, masks and marker scale, then the traits of
    its cloud (measured at the marker's scale, the fruit matched through the camera-centre similarity) against the
    synth truth, the marker scale's own error, and the issue 26 bounds it misses."""

    def percent(value: Optional[float], sign: str = "") -> str:
        return "–" if value is None else f"{100 * value:{sign}.1f} %"

    def line(row: dict) -> List[str]:
        capture = row.get("capture") or {}
        scale = capture.get("scale_error")
        traits = row.get("traits") or {}
        if "error" in traits or not traits:
            scored = [traits.get("error", "no traits (export failed?)")[:80], "–", "–"]
            missed = "all (no traits)"
        else:
            scored = [
                f"{traits['true_count']} / {traits['found_count']} / {traits['matched']}",
                f"{percent(traits.get('median_equatorial_diameter_error'))} / {percent(traits.get('median_polar_diameter_error'))}",
                percent(traits.get("height_error")),
            ]
            missed = ", ".join(chain_traits_misses(traits, scale)) or "none"
        return [
            row["scene"], fmt(row.get("iterations")), f"{fmt(metric(row, 'psnr'))} / {fmt(metric(row, 'psnr_plant'))}",
            cloud_cell(row, "mean"), *scored, percent(scale, "+"), missed,
        ]

    return table(CHAIN_TRAITS_HEADER, [line(r) for r in sorted(rows, key=lambda r: r["scene"])])
