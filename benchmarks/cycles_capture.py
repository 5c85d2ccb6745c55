"""process-data on the Cycles world (issue 27): poses, masks and marker scale on scenes our own generator did not
make, one row per scene in ``benchmarks/results/cycles_capture.jsonl`` (``world: cycles``, its ``split``).

    .venv/bin/python -m benchmarks.cycles_capture                  # the tuning scenes
    .venv/bin/python -m benchmarks.cycles_capture --split release  # once, at the end of a round, on a clean tree

Each scene is rendered once into the Cycles cache (``python -m benchmarks.cycles_world``), then run and scored as
the capture benchmark runs its own (:func:`benchmarks.capture_greenhouse.process_and_score`).
"""

from __future__ import annotations

import datetime
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Literal

import tyro

from benchmarks.capture_conditions import scale_error, verdict
from benchmarks.capture_greenhouse import ROOT, Benchmark, process_and_score
from benchmarks.cycles_world.catalogue import cached_scene, load_catalogue
from tomato_nerf.progress import CONSOLE
from tomato_nerf.synth.video import VIDEO_FILE


@dataclass
class CyclesCapture:
    split: Literal["tuning", "release"] = "tuning"
    scenes: List[str] = field(default_factory=list)
    """Scene names (default: every scene of the split)."""
    output: Path = ROOT / "benchmarks" / "results" / "cycles_capture.jsonl"


def cycles_row(name: str, catalogue) -> dict:
    """Render (or reuse) Cycles scene ``name``, run process-data on it into ``RUN_DIR / name``, score it: one row."""
    entry, spec = catalogue.scenes[name], catalogue.spec(name)
    scene = cached_scene(name, catalogue)
    row = {"benchmark": "cycles_capture", "world": "cycles", "split": entry.split, "scene": name, "kind": entry.kind,
           "seed": entry.seed, "video": spec.video, "time": datetime.datetime.now().isoformat(timespec="seconds"),
           "render_seconds": json.loads((scene / "scene.json").read_text()).get("seconds")}
    source = ["video", "--data", str(scene / VIDEO_FILE), "--every", "1"] if spec.video else ["images", "--data", str(scene / "images")]
    row |= process_and_score(scene, name, source, spec.marker_size, spec.views, Benchmark())
    row["scale_error"] = scale_error(ROOT / row["output_dir"], scene)
    row["verdict"] = verdict(row)
    return row


def main(bench: CyclesCapture) -> None:
    catalogue = load_catalogue()
    names: List[str] = list(bench.scenes) or [n for n, e in catalogue.scenes.items() if e.split == bench.split]
    for name in names:
        row = cycles_row(name, catalogue)
        bench.output.parent.mkdir(parents=True, exist_ok=True)
        with bench.output.open("a") as handle:
            handle.write(json.dumps(row) + "\n")
        iou = f"{row['mask_iou_mean']:.3f} / {row['mask_iou_min']:.3f}" if row.get("mask_iou_mean") is not None else "-"
        CONSOLE.log(f"{name}: {row['verdict']} (exit {row['exit_code']}), poses ok "
                    f"{100 * (row.get('fraction_ok') or 0):.0f} %, mask IoU {iou}, scale error {row.get('scale_error')}"
                    f"{' -- ' + row['error'] if row.get('error') else ''}")


if __name__ == "__main__":
    main(tyro.cli(CyclesCapture))
