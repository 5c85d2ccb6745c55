"""The capture-condition sweep (issue 26): does ``process-data`` give good poses and masks, or refuse with one
line, however the phone was held?

    .venv/bin/python -m benchmarks.capture_conditions --split tuning            # develop on these
    .venv/bin/python -m benchmarks.capture_conditions --split release           # once, at the final commit
    .venv/bin/python -m benchmarks.capture_conditions --conditions down30 --seeds 301

Each condition is a synthetic greenhouse capture (``tomato-nerf synth --background near``: floor, walls,
neighbouring plants; 32 photos at 224 px, one ray per pixel, unless stated) that varies one thing from the level orbit: camera
pitch, orbit radius, a partial orbit, two loops, neighbour distance, a marker on the floor, or a hand-held
video with exposure drift. Rendering is cached in ``.cache/capture_scenes/`` (as
:mod:`benchmarks.capture_greenhouse`, whose runner and scorer this reuses). A row's ``verdict``:

- ``pass``: exit 0, >= 90 % of the views within 1 deg / 1 % of the orbit radius, mask IoU >= 0.85 mean and
  >= 0.75 on every frame;
- ``refused``: a non-zero exit with one ``error:`` line (what the issue accepts on a capture it cannot do);
- ``no-masks``: exit 0 with good poses and no masks, the summary saying why (not garbage, not a pass);
- ``SILENT``: exit 0 with poses or masks below those bounds -- the failure the issue forbids;
- ``crash`` / ``timeout``.

Seeds: :data:`SPLITS` -- tuning seeds are free to look at; release seeds are run once at the end of a round
on a clean tree, and retired (notes.md) when their result changes a rule.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Dict, List, Literal, Optional

import tyro

from benchmarks import capture_greenhouse as greenhouse
from benchmarks.capture_greenhouse import IOU_MEAN, IOU_MIN, OK_FRACTION, CaptureKind, load_rows

ROOT = Path(__file__).resolve().parents[1]
SPLITS: Dict[str, tuple] = {"tuning": (301, 302, 303, 304, 305), "release": (1011, 1012)}
"""Seeds of each split (release: never looked at while rules are made)."""
RETIRED: Dict[int, str] = {
    1001: "its level-orbit miss (31 % of the views within 1 deg / 1 %) led to SIFT's first octave -2 on small frames",
    1002: "its silent two-loop masks (IoU 0.45, pot and fruit only) led to the foliage check and the box's extent "
          "from tracks of 2 views",
    1003: "its silent neighbours-0.6m masks (IoU 0.50, a neighbour inside the box and one filling views) led to the "
          "hull's split by plant bases and the blocked views",
    1004: "its silent neighbours-0.6m masks (IoU 0.73 / 0.21) led to the same",
    1005: "its silent neighbours-0.6m masks (IoU 0.74 / 0.32, a neighbour's leaf before the lens and branches the "
          "camera looks through) led to the occluded views",
    1006: "run with 1005, retired with it",
    1007: "run with 1008, retired with it",
    1008: "its silent 180-degree arc (colour-index masks passing at IoU 0.78 / 0.68 after the geometry masks took a "
          "speck of floor for the plant's base) led to the bases' share and no colour-index fallback before a near "
          "background",
    1009: "its silent 45-degree downward masks (IoU 0.85 / 0.74, a blob of floor beside the pot taking the top leaves "
          "the hull had cut from the stem) led to the bases' rise",
    1010: "run with 1009, retired with it",
}
"""Release seeds whose result changed a rule (benchmarks/results/notes.md): their rows stay in the jsonl, off the page."""

BASE = CaptureKind(views=32, res=224, supersample=1)
CONDITIONS: Dict[str, CaptureKind] = {
    "level": replace(BASE, elevation=0.0),
    "down15": replace(BASE, elevation=15.0),
    "down30": replace(BASE, elevation=30.0),
    "down45": replace(BASE, elevation=45.0),
    "radius-0.8m": replace(BASE, elevation=15.0, orbit_radius=0.8),
    "radius-2.5m": replace(BASE, elevation=15.0, orbit_radius=2.5),
    "arc270": replace(BASE, elevation=15.0, arc_deg=270.0),
    "arc180": replace(BASE, elevation=15.0, arc_deg=180.0),
    "two-loops": replace(BASE, views=40, elevation=0.0, second_elevation=35.0),
    "neighbours-2.5m": replace(BASE, elevation=15.0, neighbour_distance=2.5),
    "neighbours-0.6m": replace(BASE, elevation=15.0, neighbour_distance=0.6),
    "seedling-0.3m": replace(BASE, elevation=30.0, stem_top=0.3),
    "tall-1.8m": replace(BASE, elevation=0.0, stem_top=1.8),
    "marker-down20": replace(BASE, views=48, res=288, elevation=20.0, marker_size=0.15),  # as the user capture of issue 26
    "video-drift": replace(BASE, views=64, video=True, every=2, wobble=0.03, elevation=20.0, exposure_drift=True,
                           specular=True),
}
"""Condition name -> capture (all near background, random texture, tomato)."""


def scale_error(output: Path, scene: Path) -> Optional[float]:
    """Relative error of the metric orbit radius process-data reports (marker scale) against the true one (None
    without a metric scale). The cameras stand at one height per loop, so the mean distance from their centroid
    is the orbit radius for one loop."""
    record = output / "process_data.json"
    if not record.exists():
        return None
    summary = json.loads(record.read_text()).get("summary", {})
    if summary.get("metric_scale") is None:
        return None
    return summary["camera_orbit_radius"] / json.loads((scene / "scene.json").read_text())["orbit_radius"] - 1.0


def split_of(seed: int) -> Literal["tuning", "release"]:
    """The split :data:`SPLITS` puts ``seed`` in (InputError for a seed of none)."""
    from tomato_nerf.errors import InputError

    for name, seeds in SPLITS.items():
        if seed in seeds:
            return name  # type: ignore[return-value]
    raise InputError(f"seed {seed} is in no capture-condition split {SPLITS}", fix="use a tuning seed")


def condition_row(name: str, seed: int, bench: greenhouse.Benchmark, split: str, progress=None) -> dict:
    """process-data on condition ``name`` at ``seed`` (rendered into the capture cache, run into
    ``greenhouse.RUN_DIR/NAME-sSEED``) and scored: one sweep row, with its split, marker scale error and verdict."""
    row = greenhouse.run_one(name, seed, bench, progress=progress, kind=CONDITIONS[name])
    row.update(benchmark="capture_conditions", condition=name, split=split, world="synth")
    row["scale_error"] = scale_error(greenhouse.ROOT / row["output_dir"], greenhouse.ROOT / row["scene"])
    row["verdict"] = verdict(row)
    return row


def verdict(row: dict) -> str:
    """pass / refused / SILENT / crash / timeout (module docstring)."""
    status = row["status"]
    if status in ("refused", "crash", "timeout"):
        return status
    poses_ok = (row.get("fraction_ok") or 0.0) >= OK_FRACTION
    if row.get("mask_iou_mean") is None:
        return "no-masks" if poses_ok else "SILENT"
    masks_ok = row["mask_iou_mean"] >= IOU_MEAN and row["mask_iou_min"] >= IOU_MIN
    return "pass" if poses_ok and masks_ok else "SILENT"


@dataclass
class Sweep:
    """Run process-data on every capture condition and score poses and masks against the truth."""

    output: Path = ROOT / "benchmarks" / "results" / "capture_conditions.jsonl"
    split: Literal["tuning", "release"] = "tuning"
    conditions: List[str] = field(default_factory=lambda: list(CONDITIONS))
    seeds: List[int] = field(default_factory=list)
    """Override the split's seeds (they must belong to it)."""
    timeout: int = 1800
    render_only: bool = False
    """Render (cache) the scenes and stop."""
    page: Path = ROOT / "docs" / "capture-conditions.md"
    """Markdown page rewritten from the newest row of every condition x seed (and its picture beside it)."""


def main(sweep: Sweep) -> None:
    from tomato_nerf.errors import InputError
    from tomato_nerf.progress import CONSOLE, progress_bar

    unknown = [c for c in sweep.conditions if c not in CONDITIONS]
    if unknown:
        raise InputError(f"unknown condition(s) {', '.join(unknown)}", fix=f"use some of {', '.join(CONDITIONS)}")
    seeds = sweep.seeds or list(SPLITS[sweep.split])
    stray = [s for s in seeds if s not in SPLITS[sweep.split]]
    if stray:
        raise InputError(f"seed(s) {stray} are not {sweep.split} seeds {SPLITS[sweep.split]}")
    bench = greenhouse.Benchmark(output=sweep.output, timeout=sweep.timeout)
    runs = [(c, s) for c in sweep.conditions for s in seeds]
    with progress_bar(transient=False) as bar:
        overall = bar.add_task("capture-condition sweep", total=len(runs))
        for name, seed in runs:
            kind = CONDITIONS[name]
            render = bar.add_task(f"{name} seed {seed}: rendering", total=kind.views)
            on_view = lambda done, total: bar.update(render, completed=done)  # noqa: E731
            if sweep.render_only:
                greenhouse.cached_scene(name, kind, seed, on_view)
                bar.remove_task(render)
                bar.advance(overall)
                continue
            row = condition_row(name, seed, bench, sweep.split, progress=on_view)
            bar.remove_task(render)
            with sweep.output.open("a") as results:
                results.write(json.dumps(row) + "\n")
            bar.advance(overall)
            CONSOLE.log(
                f"{name} seed {seed}: {row['verdict']} (exit {row['exit_code']}), poses ok "
                f"{greenhouse._fmt(row.get('fraction_ok'), '.0%')}, mask IoU {greenhouse._fmt(row.get('mask_iou_mean'), '.3f')}"
                f" / {greenhouse._fmt(row.get('mask_iou_min'), '.3f')}, {row['seconds']:.0f} s"
                + (f" -- {row['error']}" if row.get("error") else "")
            )
    if not sweep.render_only:
        print(write_page(load_rows(sweep.output), sweep.page))


COLOURS = {"pass": "#4caf50", "refused": "#ffb300", "no-masks": "#ffe082", "SILENT": "#e53935", "crash": "#7b1fa2",
           "timeout": "#7b1fa2"}
"""Verdict colours of the picture: green pass, amber a clean refusal, red a silent failure."""


def newest_rows(rows: List[dict]) -> List[dict]:
    """The newest row of every condition x seed, in CONDITIONS then seed order."""
    newest = {(r["condition"], r["seed"]): r for r in rows
              if r.get("benchmark") == "capture_conditions" and r["seed"] not in RETIRED}
    order = {name: k for k, name in enumerate(CONDITIONS)}
    return [newest[key] for key in sorted(newest, key=lambda key: (order.get(key[0], 99), key[1]))]


def plot_grid(rows: List[dict], out: Path) -> Path:
    """Condition x metric grid (exit, views within 1 deg / 1 %, mask IoU mean / worst), each cell coloured by the
    row's verdict and the metric's own bound (green: meets it, red: a silent miss, amber: refused)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = ["verdict", "views ok", "IoU mean", "IoU worst"]
    fig, ax = plt.subplots(figsize=(8.5, 0.42 * len(rows) + 1.2))
    for i, row in enumerate(rows):
        refused = row["verdict"] in ("refused", "crash", "timeout")
        cells = [
            (row["verdict"], COLOURS.get(row["verdict"], "#9e9e9e")),
            _cell(row.get("fraction_ok"), OK_FRACTION, "{:.0%}", refused),
            _cell(row.get("mask_iou_mean"), IOU_MEAN, "{:.3f}", refused),
            _cell(row.get("mask_iou_min"), IOU_MIN, "{:.3f}", refused),
        ]
        for j, (text, colour) in enumerate(cells):
            ax.add_patch(plt.Rectangle((j, len(rows) - 1 - i), 1, 1, facecolor=colour, edgecolor="white"))
            ax.text(j + 0.5, len(rows) - 0.5 - i, text, ha="center", va="center", fontsize=9)
    ax.set_xlim(0, len(columns))
    ax.set_ylim(0, len(rows))
    ax.set_xticks([j + 0.5 for j in range(len(columns))], columns)
    ax.set_yticks([len(rows) - 0.5 - i for i in range(len(rows))], [f"{r['condition']} ({r['split']} {r['seed']})" for r in rows])
    ax.xaxis.tick_top()
    ax.tick_params(length=0)
    for side in ax.spines.values():
        side.set_visible(False)
    ax.set_title("green: meets the bound  amber: refused with one line  red: silent failure", fontsize=9, pad=24)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _cell(value, bound: float, spec: str, refused: bool) -> tuple:
    if value is None:
        return "–", COLOURS["refused"] if refused else "#9e9e9e"
    return spec.format(value), COLOURS["pass"] if value >= bound else COLOURS["SILENT"]


PAGE_HEAD = """# Capture conditions: process-data however the phone was held

Made by `.venv/bin/python -m benchmarks.capture_conditions --split tuning|release` (rows in
`benchmarks/results/capture_conditions.jsonl`; this page and its picture are rewritten from the newest row of
every condition x seed). Each condition is a synthetic greenhouse capture (floor, walls, neighbouring plants;
32 photos at 224 px unless the name says otherwise) that changes one thing from a level orbit; see
`benchmarks/capture_conditions.py` for the exact settings. A row passes when process-data exits 0 with >= 90 %
of the views within 1 deg and 1 % of the orbit radius and masks of IoU >= 0.85 mean, >= 0.75 on every frame;
a non-zero exit with one line naming the problem is a clean refusal; anything else that exits 0 is a silent
failure.

![capture conditions](capture-conditions.png)

"""


def write_page(rows: List[dict], page: Path) -> str:
    from tomato_nerf.staging import staged_file

    rows = newest_rows(rows)
    table = markdown_table(rows)
    plot_grid(rows, page.with_suffix(".png"))
    commits = sorted({r["commit"] for r in rows})
    with staged_file(page) as temporary:
        retired = "; ".join(f"{seed} ({why})" for seed, why in RETIRED.items())
        temporary.write_text(PAGE_HEAD + table + f"\n\nCommits: {', '.join(commits) or '–'}.\n\nRetired release seeds, "
                             f"not shown: {retired or 'none'}.\n")
    return table


def markdown_table(rows: List[dict]) -> str:
    """One line per row (give :func:`newest_rows`)."""
    lines = ["| condition | split | seed | verdict | exit | views ok | mask IoU mean / worst | mask method | scale error | error |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    fmt = greenhouse._fmt
    for row in rows:
        lines.append(
            f"| {row['condition']} | {row['split']} | {row['seed']} | {row['verdict']} | {row['exit_code']} | {fmt(row.get('fraction_ok'), '.0%')} | "
            f"{fmt(row.get('mask_iou_mean'), '.3f')} / {fmt(row.get('mask_iou_min'), '.3f')} | {row.get('mask_method') or '–'} | "
            f"{fmt(row.get('scale_error'), '+.2f', 100.0)}{' %' if row.get('scale_error') is not None else ''} | "
            f"{problem(row.get('error'))} |"
        )
    return "\n".join(lines)


def problem(error: Optional[str], width: int = 160) -> str:
    """What an ``error: PATH: problem -- fix`` line says is wrong, without the path and the fix, cut to ``width``."""
    if not error:
        return ""
    text = error.removeprefix("error: ").split(" -- ")[0]
    head, _, rest = text.partition(": ")
    text = rest if rest and "/" in head else text
    return text if len(text) <= width else text[: width - 1] + "…"


if __name__ == "__main__":
    from tomato_nerf.errors import exit_on_user_error

    with exit_on_user_error():
        main(tyro.cli(Sweep))
