"""End-to-end metric scale from a printed marker: ``tomato-nerf synth --marker-size`` -> ``process-data --marker-size``.

    .venv/bin/python -m benchmarks.marker_scale            # seeds 201 202, backgrounds near infinity

For every seed x background: a synth tomato with a 0.10 m DICT_4X4_50 marker on the ground beside the pot
(40 views at 256 px, supersample 3; rendered once, cached under ``.cache/marker_scenes/``), then
``process-data images --marker-size 0.10`` on its images (real SfM). The scale error compares the processed
scene's camera centres, now in metres, with the true ones (the synth scene's transforms.json), over all pairs
of registered views:

    scale error = median_{i < j} |C'_i - C'_j| / |C_i - C_j| - 1

beside process-data's own relative uncertainty (transforms.json ``metric_scale.uncertainty``), the markers and
corner observations it used, and how many views OpenCV finds the marker in (``detect_markers`` with the true
cameras), how far its corners lie from the true projections and the median ratio of detected to true side length
in pixels (the detector's bias, which a scale error follows), and a diagnostic (:func:`linear_light_check`): the
scale error had the corners been found in linear light. One JSON row per run is appended to ``benchmarks/results/marker_scale.jsonl`` and printed.
Seeds 201 and 202 are the benchmark's; the tests (tests/synth/test_synth_marker.py) use others.
"""

from __future__ import annotations

import datetime
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np
import tyro

from benchmarks.capture_greenhouse import cpu_name, error_line, git_commit, render_once

ROOT = Path(__file__).resolve().parents[1]
SCENE_CACHE = ROOT / ".cache" / "marker_scenes"
RUN_DIR = ROOT / ".cache" / "marker_runs"


@dataclass
class Benchmark:
    """Marker scale end to end on synthetic tomato orbits."""

    output: Path = ROOT / "benchmarks" / "results" / "marker_scale.jsonl"
    """Results file (one JSON row appended per run)."""
    seeds: List[int] = field(default_factory=lambda: [201, 202])
    backgrounds: List[str] = field(default_factory=lambda: ["near", "infinity"])
    marker_size: float = 0.10
    """Side of the marker's black square, metres (synth and process-data)."""
    views: int = 40
    res: int = 256
    supersample: int = 3
    elevation: float = 10.0
    """Camera elevation, degrees (synth's default)."""
    timeout: int = 1800
    """Seconds before a process-data run is killed (status timeout)."""
    extra_args: List[str] = field(default_factory=list)
    """Passed on to every process-data call."""

    def scene_args(self, seed: int, background: str) -> Dict[str, object]:
        """make_scene's keyword arguments."""
        return dict(
            kind="tomato", views=self.views, res=self.res, seed=seed, supersample=self.supersample, background=background,
            elevation_deg=self.elevation, marker_size=self.marker_size, marker_id=0, gt_points=20_000,
        )


def cached_scene(args: Dict[str, object]) -> tuple[Path, Optional[float]]:
    """(scene folder, render seconds or None when it was cached); the print's margin is part of the stamp."""
    from tomato_nerf.synth.marker import MARGIN_CELLS

    name = "{background}-v{views}-r{res}-ss{supersample}-e{elevation_deg:g}-m{marker_size:g}-s{seed}".format(**args)
    path = SCENE_CACHE / name
    margin = {"marker_margin_cells": MARGIN_CELLS}
    return path, render_once(path, args, "marker_benchmark_args.json", stamp_extra=margin)


def detections(scene: Path) -> dict:
    """In how many views OpenCV finds the scene's marker, and its corners' distance (px) to the true projections."""
    from PIL import Image

    from tomato_nerf.capture.markers import detect_markers, marker_detector
    from tomato_nerf.capture.triangulation import frame_cameras

    marker = json.loads((scene / "scene.json").read_text())["marker"]
    corners = np.array(marker["corners"])
    detector = marker_detector(marker["dictionary"])
    errors, ratios, found = [], [], 0
    cameras = frame_cameras(json.loads((scene / "transforms.json").read_text()))
    for name, camera in sorted(cameras.items()):
        seen = detect_markers(detector, np.asarray(Image.open(scene / "images" / name).convert("RGB")), camera)
        if marker["id"] in seen:
            found += 1
            detected, true = seen[marker["id"]], camera.project(corners)
            errors.append(np.linalg.norm(detected - true, axis=1))
            ratios.append(np.linalg.norm(detected - np.roll(detected, -1, 0), axis=1) / np.linalg.norm(true - np.roll(true, -1, 0), axis=1))
    errors = np.concatenate(errors) if errors else np.zeros(0)
    ratios = np.concatenate(ratios) if ratios else np.zeros(0)
    return {
        "views_detected": found,
        "views_whole_sheet": marker["views_seeing_whole_sheet"],
        "corner_error_px_mean": round(float(errors.mean()), 3) if len(errors) else None,
        "corner_error_px_max": round(float(errors.max()), 3) if len(errors) else None,
        # detected / true side length in the image (1 = unbiased; < 1: the corners are found inside the square)
        "detected_side_ratio_median": round(float(np.median(ratios)), 4) if len(ratios) else None,
    }


def scale_error(output: Path, scene: Path) -> dict:
    """Median ratio of recovered to true camera-centre distances over all pairs of registered views, minus 1."""
    from tomato_nerf.metrics.capture_scoring import recovered_poses, true_poses, view_name

    truth = true_poses(scene)
    recovered = {view_name(source): c2w for source, c2w in recovered_poses(output).items()}
    names = sorted(set(recovered) & set(truth))
    ours = np.array([recovered[n][:3, 3] for n in names])
    true = np.array([truth[n][:3, 3] for n in names])
    i, j = np.triu_indices(len(names), 1)
    ratio = np.linalg.norm(ours[i] - ours[j], axis=1) / np.linalg.norm(true[i] - true[j], axis=1)
    median = float(np.median(ratio))
    return {
        "registered": len(names),
        "scale_error": round(median - 1.0, 5),
        "pair_ratio_spread": round(float(1.4826 * np.median(np.abs(ratio - median))), 5),
    }


def linear_light_check(output: Path, marker_size: float, error: float) -> Optional[dict]:
    """Diagnostic, not what process-data does: the scale measured again on the processed (metric) poses, with the
    corners found in linear light (the frames' sRGB decoded, ``c_lin = ((c + 0.055) / 1.055)^2.4``, before
    ``detect_markers``), and the scale error that would give: ``(1 + error) s_lin - 1``. ``srgb_metres_per_unit``:
    the same re-measurement on the sRGB frames (process-data's way; 1.0 when it is reproduced)."""
    from PIL import Image

    from tomato_nerf.capture.markers import detect_markers, marker_detector
    from tomato_nerf.capture.scale import ScaleOptions, marker_scale
    from tomato_nerf.capture.triangulation import frame_cameras
    from tomato_nerf.errors import InputError
    from tomato_nerf.synth.lighting import srgb_to_linear

    transforms = json.loads((output / "transforms.json").read_text())
    cameras = frame_cameras(transforms)
    options = ScaleOptions(marker_size=marker_size)
    detector = marker_detector(options.marker_dictionary)
    results = {}
    for light in ("srgb", "linear"):
        observations: Dict[int, Dict[str, np.ndarray]] = {}
        for name, camera in sorted(cameras.items()):
            with Image.open(output / "images" / name) as image:
                rgb = np.asarray(image.convert("RGB"))
            for marker_id, corners in detect_markers(detector, srgb_to_linear(rgb / 255.0) if light == "linear" else rgb, camera).items():
                observations.setdefault(marker_id, {})[name] = corners
        try:
            results[light] = marker_scale(observations, cameras, options)
        except InputError:
            return None
    linear = results["linear"]
    return {
        "srgb_metres_per_unit": round(results["srgb"].metres_per_unit, 5),
        "linear_metres_per_unit": round(linear.metres_per_unit, 5),
        "linear_frames": linear.details["frames"],
        "linear_uncertainty": round(float(linear.uncertainty or 0.0), 5),
        "scale_error_linear_light": round((1.0 + error) * linear.metres_per_unit - 1.0, 5),
    }


def run_one(seed: int, background: str, bench: Benchmark) -> dict:
    args = bench.scene_args(seed, background)
    scene, render_seconds = cached_scene(args)
    dest = RUN_DIR / scene.name
    if dest.exists():
        shutil.rmtree(dest)
    command = [
        str(Path(sys.executable).with_name("tomato-nerf")), "process-data", "images", "--data", str(scene / "images"),
        "--output-dir", str(dest), "--marker-size", f"{bench.marker_size:g}", *bench.extra_args,
    ]
    load = os.getloadavg()
    start = time.perf_counter()
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=bench.timeout, cwd=ROOT)
        exit_code, stderr = done.returncode, done.stderr
    except subprocess.TimeoutExpired as expired:
        exit_code, stderr = None, expired.stderr.decode(errors="replace") if isinstance(expired.stderr, bytes) else (expired.stderr or "")
    seconds = time.perf_counter() - start
    RUN_DIR.mkdir(parents=True, exist_ok=True)
    (RUN_DIR / f"{scene.name}.stderr.txt").write_text(stderr)
    row = {
        "benchmark": "marker_scale",
        "time": datetime.datetime.now().isoformat(timespec="seconds"),
        "seed": seed,
        "background": background,
        "capture": {k: v for k, v in args.items() if k != "seed"},
        "exit_code": exit_code,
        "error": error_line(stderr) if exit_code != 0 else None,
        "seconds": round(seconds, 1),
        "render_seconds": None if render_seconds is None else round(render_seconds, 1),
        "load_average_start": [round(x, 2) for x in load],
        "command": " ".join(command[1:]),
        "commit": git_commit(),
        "machine": {"cpu": cpu_name(), "cores": os.cpu_count()},
        "scene": str(scene.relative_to(ROOT)),
        **detections(scene),
    }
    transforms = dest / "transforms.json"
    if exit_code == 0 and transforms.exists():
        record = json.loads(transforms.read_text()).get("metric_scale", {})
        row["metric_scale"] = record
        row["reported_uncertainty"] = record.get("uncertainty")
        row["markers"], row["observations"] = record.get("markers"), record.get("observations")
        row.update(scale_error(dest, scene))
        row["linear_light_check"] = linear_light_check(dest, bench.marker_size, row["scale_error"])
        row["status"] = "ok" if abs(row["scale_error"]) <= 0.01 else "off"
    else:
        row["status"] = "timeout" if exit_code is None else "refused" if (row["error"] or "").startswith("error:") else "crash"
    return row


def main(bench: Benchmark) -> None:
    bench.output.parent.mkdir(parents=True, exist_ok=True)
    for background in bench.backgrounds:
        for seed in bench.seeds:
            row = run_one(seed, background, bench)
            with bench.output.open("a") as results:
                results.write(json.dumps(row) + "\n")
            error = row.get("scale_error")
            print(
                f"{background} seed {seed}: {row['status']} (exit {row['exit_code']}), marker detected in {row['views_detected']} / "
                f"{bench.views} views (whole sheet in {row['views_whole_sheet']}), registered {row.get('registered', '-')}, "
                + (f"scale error {error:+.2%}, reported uncertainty {row['reported_uncertainty'] or 0:.2%}, " if error is not None else "")
                + f"markers {row.get('markers', '-')}, observations {row.get('observations', '-')}, process-data {row['seconds']:.0f} s"
                + (
                    f"; diagnostic: corners found in linear light -> scale error {row['linear_light_check']['scale_error_linear_light']:+.2%} "
                    f"({row['linear_light_check']['linear_frames']} frames)"
                    if row.get("linear_light_check")
                    else ""
                )
                + (f" -- {row['error']}" if row.get("error") else ""),
                flush=True,
            )


if __name__ == "__main__":
    from tomato_nerf.errors import exit_on_user_error

    with exit_on_user_error():
        main(tyro.cli(Benchmark))
