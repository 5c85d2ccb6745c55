"""Real photo sets through ``process-data`` with default options (issue 26): poses against the set's own.

    .venv/bin/python -m benchmarks.real_captures                       # every capture found
    .venv/bin/python -m benchmarks.real_captures --captures fern

Captures (each skipped with a line when its folder is absent):

- ``fox``: instant-ngp's 50 phone photos of a fox figurine (``data/nerf/fox`` of NVlabs/instant-ngp: ``images/``
  and its ``transforms.json``, whose poses are the reference); put it at ``--fox`` (default ``.cache/real/fox``).
  Its photo numbers skip 0005 etc.: a walk with gaps as phones leave them.
- ``fox-gap``: the same with 8 consecutive photos (0020-0027) deleted -- a pause or a discarded blurry run.
- ``fern``: the LLFF fern, ``../shared/data/fern/images_8`` (20 hand-held photos, forward-facing), against
  ``poses_bounds.npy``.

The recovered camera centres are aligned to the reference ones by a similarity
(:func:`tomato_nerf.metrics.capture_scoring.score`); a view is ok within 1 deg and 1 % of the reference cameras'
radius (their mean distance from their centroid). A row: exit code, the ``error:`` line if any, views ok, median
errors, the mask method and the summary's mask note; appended to ``benchmarks/results/real_captures.jsonl``.
"""

from __future__ import annotations

import datetime
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List

import numpy as np
import tyro

from benchmarks.capture_greenhouse import cpu_name, error_line, git_commit

ROOT = Path(__file__).resolve().parents[1]
FOX_GAP = [f"{k:04d}.jpg" for k in range(20, 28)]
"""Photos the fox-gap capture leaves out."""


@dataclass
class RealCaptures:
    captures: List[str] = field(default_factory=lambda: ["fox", "fox-gap", "fern"])
    fox: Path = ROOT / ".cache" / "real" / "fox"
    """instant-ngp's fox folder (images/, transforms.json)."""
    fern: Path = ROOT.parent / "shared" / "data" / "fern"
    output: Path = ROOT / "benchmarks" / "results" / "real_captures.jsonl"
    timeout: int = 3600


def fox_reference(folder: Path) -> Dict[str, np.ndarray]:
    """{photo name: OpenGL camera-to-world} from instant-ngp's transforms.json."""
    meta = json.loads((folder / "transforms.json").read_text())
    return {Path(f["file_path"]).name: np.array(f["transform_matrix"], dtype=float) for f in meta["frames"]}


def fern_reference(folder: Path, level: str = "images_8") -> Dict[str, np.ndarray]:
    """{photo name: OpenGL camera-to-world} from LLFF's poses_bounds.npy (rows in sorted-name order; rotation
    columns are converted by :func:`tomato_nerf.capture.llff.read_poses_bounds`)."""
    from tomato_nerf.capture.llff import read_poses_bounds

    poses = read_poses_bounds(folder / "poses_bounds.npy")
    names = sorted(p.name for p in (folder / level).iterdir())
    return dict(zip(names, poses.c2w))


def score_against(output: Path, reference: Dict[str, np.ndarray], total: int) -> dict:
    from tomato_nerf.metrics.capture_scoring import recovered_poses, score

    recovered = recovered_poses(output)
    names = sorted(name for name in recovered if name in reference)
    centres = np.stack([m[:3, 3] for m in reference.values()])
    radius = float(np.linalg.norm(centres - centres.mean(axis=0), axis=1).mean())
    if not names:
        return score(np.zeros((0, 4, 4)), np.zeros((0, 4, 4)), total, radius)
    return score(np.stack([recovered[n] for n in names]), np.stack([reference[n] for n in names]), total, radius)


def run_capture(name: str, bench: RealCaptures) -> dict:
    """One row (``{"capture": name, "skipped": why}`` when the data is absent)."""
    if name in ("fox", "fox-gap"):
        if not (bench.fox / "transforms.json").exists():
            return {"capture": name, "skipped": f"no fox at {bench.fox} (data/nerf/fox of NVlabs/instant-ngp)"}
        reference = fox_reference(bench.fox)
        images = bench.fox / "images"
    elif name == "fern":
        if not (bench.fern / "poses_bounds.npy").exists():
            return {"capture": name, "skipped": f"no LLFF fern at {bench.fern}"}
        reference = fern_reference(bench.fern)
        images = bench.fern / "images_8"
    else:
        raise SystemExit(f"error: unknown capture {name} -- use fox, fox-gap or fern")
    work = Path(tempfile.mkdtemp(prefix=f"real-{name}-"))
    try:
        if name == "fox-gap":
            kept = work / "images"
            kept.mkdir()
            for photo in sorted(images.iterdir()):
                if photo.name not in FOX_GAP:
                    shutil.copy2(photo, kept / photo.name)
            images = kept
        photos = len(list(images.iterdir()))
        output = work / "scene"
        command = [str(Path(sys.executable).with_name("tomato-nerf")), "process-data", "images", "--data", str(images),
                   "--output-dir", str(output)]
        load = os.getloadavg()
        start = time.perf_counter()
        try:
            done = subprocess.run(command, capture_output=True, text=True, timeout=bench.timeout, cwd=ROOT)
            exit_code, stderr = done.returncode, done.stderr
        except subprocess.TimeoutExpired:
            exit_code, stderr = None, ""
        row = {
            "benchmark": "real_captures", "split": "real", "world": "real",
            "time": datetime.datetime.now().isoformat(timespec="seconds"), "capture": name, "photos": photos,
            "exit_code": exit_code, "error": error_line(stderr) if exit_code != 0 else None,
            "seconds": round(time.perf_counter() - start, 1), "load_average_start": [round(x, 2) for x in load],
            "command": "process-data images --data " + (str(images.relative_to(work)) if name == "fox-gap" else str(images)),
            "commit": git_commit(), "machine": {"cpu": cpu_name(), "cores": os.cpu_count()},
        }
        if exit_code == 0:
            row.update(score_against(output, reference, photos))
            summary = json.loads((output / "process_data.json").read_text())["summary"]
            row.update({key: summary.get(key) for key in ("mask_method", "mask_note", "mask_checks", "mask_coverage")})
        return row
    finally:
        shutil.rmtree(work, ignore_errors=True)


def main(bench: RealCaptures) -> None:
    from tomato_nerf.progress import CONSOLE

    for name in bench.captures:
        row = run_capture(name, bench)
        if "skipped" in row:
            CONSOLE.log(f"{name}: skipped ({row['skipped']})")
            continue
        bench.output.parent.mkdir(parents=True, exist_ok=True)
        with bench.output.open("a") as handle:
            handle.write(json.dumps(row) + "\n")
        views = f"{100 * row['fraction_ok']:.0f} % of the views within 1 deg / 1 %" if "fraction_ok" in row else "no poses"
        CONSOLE.log(f"{name}: exit {row['exit_code']}, {views}, masks {row.get('mask_method')} -- "
                    f"{row.get('error') or row.get('mask_note') or ''}")


if __name__ == "__main__":
    main(tyro.cli(RealCaptures))
