"""The capture benchmark (issue 13): does ``tomato-nerf process-data`` recover the true poses and the target's
masks on greenhouse-like synthetic captures, or refuse with one line?

    .venv/bin/python -m benchmarks.capture_greenhouse --output benchmarks/results/capture.jsonl
    .venv/bin/python -m benchmarks.capture_greenhouse --kinds near-random-images --seeds 101   # one row

For every capture kind x seed (one run at a time): render the synth scene (cached in .cache/capture_scenes/),
run ``tomato-nerf process-data images|video`` as a subprocess (exit code, its one-line ``error:`` if any,
wall time, load average at the start), score the result with
:func:`tomato_nerf.metrics.capture_scoring.score_processed_scene`, append one JSON row to ``--output`` and
rewrite the markdown table (``--table``, docs/benchmarks-capture.md) from the newest row of every kind x seed.

Kinds (40 views at 256 px, supersample 3, tomato; seeds 101, 102 are the benchmark's, tests use others):

- ``near-random-images``: ``--background near`` (noise-textured floor and walls, 5 neighbours of other seeds)
- ``near-regular-images``: ``--background-texture regular`` (identical tiles / panes, 8 copies of the target)
- ``near-random-video``: 80 views on a hand-held path (``--wobble 0.03``) as ``video.mp4``,
  ``process-data video --every 2`` (40 frames; frame k = view k)
- ``infinity-images``: today's scenes, the background at infinity

Status: ``ok`` (exit 0, >= 90 % of views within 1 deg and 1 % of the orbit radius), ``refused`` (non-zero
exit with an ``error:`` line: what issue 13 accepts on a bad capture), ``WRONG`` (exit 0 but poses off: a
silent failure), ``crash`` (non-zero exit without an ``error:`` line) or ``timeout``. Masks pass when the
target-mask IoU is >= 0.85 mean and >= 0.75 on every frame.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import tyro

ROOT = Path(__file__).resolve().parents[1]
SCENE_CACHE = ROOT / ".cache" / "capture_scenes"
RUN_DIR = ROOT / ".cache" / "capture_runs"
OK_FRACTION = 0.9
IOU_MEAN, IOU_MIN = 0.85, 0.75


@dataclass(frozen=True)
class CaptureKind:
    """One kind of capture: how the synth scene is rendered and how process-data reads it."""

    background: str = "near"
    texture: str = "random"
    views: int = 40
    res: int = 256
    supersample: int = 3
    video: bool = False
    every: int = 1
    """process-data video --every (video kinds only)."""
    wobble: float = 0.0
    elevation: Optional[float] = None
    """Camera pitch down at the plant's centre, degrees (None: the generator's default, 10)."""
    orbit_radius: float = 0.0
    """Horizontal orbit radius, m (0: the plant fills the frame)."""
    arc_deg: float = 360.0
    second_elevation: Optional[float] = None
    """A second loop at this pitch (half the views each)."""
    neighbour_distance: float = 0.0
    marker_size: float = 0.0
    exposure_drift: bool = False
    specular: bool = False
    stem_top: float = 0.0
    """Top of the stem, m above the floor (0: the kind's 0.7-0.9 m)."""

    def scene_args(self, seed: int) -> Dict[str, object]:
        """make_scene's keyword arguments (the sweep's settings only where they differ from the default capture,
        so the cached scenes of the original kinds keep their stamps)."""
        from tomato_nerf.synth.cameras import CameraPath

        args: Dict[str, object] = dict(
            kind="tomato",
            views=self.views,
            res=self.res,
            seed=seed,
            supersample=self.supersample,
            background=self.background,
            background_texture=self.texture,
            video=self.video,
            wobble=self.wobble,
            gt_points=20_000,
        )
        if self.elevation is not None:
            args["elevation_deg"] = self.elevation
        if (self.orbit_radius, self.arc_deg, self.second_elevation) != (0.0, 360.0, None):
            args["path"] = CameraPath(radius=self.orbit_radius, arc_deg=self.arc_deg, second_elevation_deg=self.second_elevation)
        optional = dict(neighbour_distance=self.neighbour_distance, marker_size=self.marker_size,
                        exposure_drift=self.exposure_drift, specular=self.specular, stem_top=self.stem_top)
        args.update({key: value for key, value in optional.items() if value})
        return args

    def scene_id(self, seed: int) -> str:
        """The cache folder's name: the original kinds' names, the sweep's settings appended where they differ."""
        name = f"{self.background}-{self.texture}-v{self.views}-r{self.res}-s{seed}" + ("-video" if self.video else "")
        extra = {"el": self.elevation, "rad": self.orbit_radius or None, "arc": None if self.arc_deg >= 360 else self.arc_deg,
                 "el2": self.second_elevation, "nb": self.neighbour_distance or None, "mk": self.marker_size or None,
                 "drift": self.exposure_drift or None, "spec": self.specular or None, "st": self.stem_top or None}
        return name + "".join(f"-{key}{'' if value is True else f'{value:g}'}" for key, value in extra.items() if value is not None)

    @property
    def expected_frames(self) -> int:
        """Views process-data is given: all images, or the frames --every keeps (0, N, 2N, ...)."""
        return len(range(0, self.views, self.every)) if self.video else self.views


KINDS: Dict[str, CaptureKind] = {
    "near-random-images": CaptureKind(),
    "near-regular-images": CaptureKind(texture="regular"),
    "near-random-video": CaptureKind(views=80, video=True, every=2, wobble=0.03),
    "infinity-images": CaptureKind(background="infinity"),
}
SEEDS = (101, 102)


@dataclass
class Benchmark:
    """Run process-data on greenhouse-like synthetic captures and score poses and masks against the truth."""

    output: Path = ROOT / "benchmarks" / "results" / "capture.jsonl"
    """Results file (one JSON row appended per run)."""
    table: Path = ROOT / "docs" / "benchmarks-capture.md"
    """Markdown page rewritten from the newest row of every kind x seed in ``output``."""
    kinds: List[str] = field(default_factory=lambda: list(KINDS))
    """Capture kinds to run (see the module docstring)."""
    seeds: List[int] = field(default_factory=lambda: list(SEEDS))
    timeout: int = 3600
    """Seconds before a process-data run is killed (status timeout)."""
    extra_args: List[str] = field(default_factory=list)
    """Passed on to every process-data call (e.g. --extra-args --matching sequential)."""


def load_rows(path: Path) -> List[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.exists() else []


def render_once(path: Path, args: Dict[str, object], stamp_name: str, progress=None,
                stamp_extra: Optional[Dict[str, object]] = None, stamp: Optional[Dict[str, object]] = None) -> Optional[float]:
    """Render ``make_scene(path, **args)`` unless ``path`` already holds a complete scene made with the same ``args``
    (and ``stamp_extra``: settings that are not make_scene arguments, e.g. a default that changed); the render
    seconds, or None when the cached scene was kept. The settings (``stamp``: ``args`` as JSON, when they hold
    objects) are stamped in ``path / stamp_name``."""
    from tomato_nerf.synth.scene import SceneInfo, make_scene

    settings = dict(stamp or args) | dict(stamp_extra or {})
    stamp = path / stamp_name
    if stamp.exists() and json.loads(stamp.read_text()) == settings:
        try:
            SceneInfo.load(path)
            return None
        except Exception:  # noqa: BLE001 -- a half-written cache entry: render again
            pass
    start = time.perf_counter()
    make_scene(path, progress=progress, **args)
    stamp.write_text(json.dumps(settings, indent=1))
    return time.perf_counter() - start


def cached_scene(name: str, kind: CaptureKind, seed: int, progress=None) -> tuple[Path, Optional[float]]:
    """(scene folder, render seconds or None when it was cached): rendered once per kind's scene settings."""
    args = kind.scene_args(seed)
    path = SCENE_CACHE / kind.scene_id(seed)
    stamp = {key: (asdict(value) if is_dataclass(value) else value) for key, value in args.items()}
    return path, render_once(path, args, "capture_benchmark_args.json", progress, stamp=stamp)


def _text(output: Any) -> str:
    """A timed-out subprocess's captured output as text (bytes, str or None)."""
    return output.decode(errors="replace") if isinstance(output, bytes) else (output or "")


def error_line(stderr: str) -> Optional[str]:
    """The command's one-line ``error: ...`` (the last one), else the last line of a traceback, else None."""
    lines = [line.strip() for line in stderr.splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith("error:")]
    if errors:
        return errors[-1]
    return lines[-1] if lines and "Traceback" in stderr else None


RESULT_PATHS = ("benchmarks/results/", "docs/", "README.md")
"""Tracked paths that hold results and prose, not code: their changes (rows a running sweep appends, the pages it
rewrites) do not make a row's commit dirty."""


def git_commit() -> str:
    """HEAD's short hash, "+dirty" when tracked code (anything outside :data:`RESULT_PATHS`) differs from it."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT, capture_output=True, text=True).stdout
        dirty = [line[3:] for line in status.splitlines() if line[3:] and not line[3:].startswith(RESULT_PATHS)]
        return head + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def status_of(exit_code: Optional[int], error: Optional[str], fraction_ok: Optional[float]) -> str:
    if exit_code is None:
        return "timeout"
    if exit_code != 0:
        return "refused" if error and error.startswith("error:") else "crash"
    return "ok" if fraction_ok is not None and fraction_ok >= OK_FRACTION else "WRONG"


def run_one(name: str, seed: int, bench: Benchmark, progress=None, kind: Optional[CaptureKind] = None) -> dict:
    """Render (or reuse) the scene, run process-data on it, score it: one results row (``kind``: default
    ``KINDS[name]``)."""
    from tomato_nerf.synth.video import VIDEO_FILE

    kind = kind or KINDS[name]
    scene, render_seconds = cached_scene(name, kind, seed, progress)
    source = ["video", "--data", str(scene / VIDEO_FILE), "--every", str(kind.every)] if kind.video else ["images", "--data", str(scene / "images")]
    row = {
        "benchmark": "capture_greenhouse",
        "time": datetime.datetime.now().isoformat(timespec="seconds"),
        "kind": name,
        "seed": seed,
        "capture": {k: (asdict(v) if is_dataclass(v) else v) for k, v in kind.scene_args(seed).items() if k != "seed"}
        | {"every": kind.every},
        "expected_frames": kind.expected_frames,
        "render_seconds": None if render_seconds is None else round(render_seconds, 1),
    }
    row |= process_and_score(scene, f"{name}-s{seed}", source, kind.marker_size, kind.expected_frames, bench)
    meta = json.loads((scene / "scene.json").read_text())
    visibility = meta.get("surroundings", {}).get("visibility", [])
    row["neighbours_seen"] = sum(1 for v in visibility if v["views_visible"] >= 3)
    return row


def process_and_score(scene: Path, run_name: str, source: List[str], marker_size: float, expected: int,
                      bench: Benchmark) -> dict:
    """``tomato-nerf process-data SOURCE`` on a rendered ``scene`` into ``RUN_DIR / run_name`` (its stdout and
    stderr kept beside it), scored against the scene's truth: the row's fields of the run."""
    from tomato_nerf.metrics.capture_scoring import score_processed_scene

    dest = RUN_DIR / run_name
    if dest.exists():
        shutil.rmtree(dest)
    marker = ["--marker-size", f"{marker_size:g}"] if marker_size else []
    command = [str(Path(sys.executable).with_name("tomato-nerf")), "process-data", *source, "--output-dir", str(dest), *marker,
               *bench.extra_args]
    load = os.getloadavg()
    start = time.perf_counter()
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=bench.timeout, cwd=ROOT)
        exit_code, stdout, stderr = done.returncode, done.stdout, done.stderr
    except subprocess.TimeoutExpired as expired:
        exit_code, stdout, stderr = None, _text(expired.stdout), _text(expired.stderr)
    seconds = time.perf_counter() - start
    RUN_DIR.mkdir(parents=True, exist_ok=True)
    (RUN_DIR / f"{run_name}.stderr.txt").write_text(stderr)
    (RUN_DIR / f"{run_name}.console.txt").write_text(stdout)  # the mask methods' check rows, the SfM attempts
    error = error_line(stderr) if exit_code != 0 else None
    row = {
        "exit_code": exit_code,
        "error": error,
        "seconds": round(seconds, 1),
        "load_average_start": [round(x, 2) for x in load],
        "command": " ".join(command[1:]),
        "commit": git_commit(),
        "machine": {"cpu": cpu_name(), "cores": os.cpu_count()},
        "scene": str(scene.relative_to(ROOT)),
        "output_dir": str(dest.relative_to(ROOT)),
    }
    fraction_ok = None
    if exit_code == 0 and (dest / "process_data.json").exists():
        result = score_processed_scene(dest, scene, expected=expected)
        row.update(result.row())
        row["mask_ious"] = {k: round(v, 4) for k, v in result.mask_ious.items()}
        fraction_ok = result.fraction_ok
        row["masks_pass"] = result.mask_iou_mean is not None and result.mask_iou_mean >= IOU_MEAN and result.mask_iou_min >= IOU_MIN
        summary = json.loads((dest / "process_data.json").read_text()).get("summary", {})
        row["reported_reprojection_error_px"] = summary.get("mean_reprojection_error_px")
    row["status"] = status_of(exit_code, error, fraction_ok)
    return row


def _fmt(value, spec: str, scale: float = 1.0) -> str:
    return "–" if value is None or value != value else format(value * scale, spec)


def markdown_table(rows: Sequence[dict]) -> str:
    """One line per kind x seed (the newest row of each), in KINDS then seed order."""
    newest: Dict[tuple, dict] = {}
    for row in rows:
        if row.get("benchmark") == "capture_greenhouse":
            newest[(row["kind"], row["seed"])] = row
    order = {name: i for i, name in enumerate(KINDS)}
    header = ["kind", "seed", "exit / status", "registered", "% views within 1° & 1 %", "median rotation (°)",
              "median position (% radius)", "mask IoU mean / min", "mask method", "seconds", "load at start"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for (kind, seed), row in sorted(newest.items(), key=lambda item: (order.get(item[0][0], 99), item[0][1])):
        exit_status = f"{row['exit_code']} / {row['status']}"
        if row.get("error"):
            exit_status += f": {row['error'][:120]}"
        registered = f"{row['registered']} / {row['expected_frames']}" if "registered" in row else f"– / {row['expected_frames']}"
        iou = f"{_fmt(row.get('mask_iou_mean'), '.3f')} / {_fmt(row.get('mask_iou_min'), '.3f')}"
        lines.append("| " + " | ".join([
            kind, str(seed), exit_status, registered, _fmt(row.get("fraction_ok"), ".0f", 100.0),
            _fmt(row.get("rotation_deg_median"), ".2f"), _fmt(row.get("position_rel_median"), ".2f", 100.0), iou,
            row.get("mask_method") or "–", _fmt(row.get("seconds"), ".0f"), _fmt(row["load_average_start"][0], ".1f"),
        ]) + " |")
    return "\n".join(lines)


PAGE_HEAD = """# Capture benchmark: process-data on greenhouse-like synthetic captures

Made by `.venv/bin/python -m benchmarks.capture_greenhouse --output benchmarks/results/capture.jsonl`
(`--kinds` / `--seeds` run a subset; this page is rewritten from the newest row of every kind x seed in the
results file). Issue 13 asks for: either >= 90 % of the views within 1° and 1 % of the orbit radius, or a
non-zero exit with one line naming the problem (never a success with wrong poses); and target-mask IoU
>= 0.85 mean, >= 0.75 on every frame, the neighbours excluded.

| kind | what the capture is |
|---|---|
| near-random-images | `tomato-nerf synth --background near`: 40 views at 256 px (supersample 3) of a tomato orbit; concrete floor and corrugated walls with non-repeating noise textures, 5 neighbours of other seeds 1.6-2.6 m away; `process-data images` |
| near-regular-images | as above with `--background-texture regular`: identical 0.3 m floor tiles, identical 0.6 m glass panes, posts every 1.8 m, pipes, and 8 exact copies of the target on a square grid (one straight behind the target every 45°) |
| near-random-video | near-random with 80 views on a smooth hand-held path (`--wobble 0.03`: height and radius vary by ±3 cm) written as `video.mp4` (H.264 yuv444p, CRF 14; frame k = view k); `process-data video --every 2` (40 frames; the source `video.mp4#k` is view k) |
| infinity-images | today's scenes: the greenhouse at infinity (no parallax), no neighbours |

Scored by `tomato_nerf.metrics.capture_scoring.score_processed_scene`: camera centres aligned to the truth by
a similarity (Umeyama), rotation error per view, centre error as % of the true orbit radius; unregistered
views count as failures. Mask IoU of `DEST/masks` against the true target masks (`SCENE/masks`, 255 = plant
or pot) over the registered frames. Status: ok (exit 0, >= 90 % views good), refused (non-zero exit with
an `error:` line), WRONG (exit 0 with poses off: a silent failure), crash, timeout. Seeds 101 and 102 are
the benchmark's; the tests use other seeds. Seconds: process-data wall time on this machine (2 cores),
with the 1-minute load average at the start; rendering is cached and not counted.

"""


def write_page(rows: Sequence[dict], path: Path) -> str:
    from tomato_nerf.staging import staged_file

    table = markdown_table(rows)
    machines = sorted({f"{r['machine']['cpu']} ({r['machine']['cores']} cores)" for r in rows if r.get("benchmark") == "capture_greenhouse"})
    commits = sorted({r["commit"] for r in rows if r.get("benchmark") == "capture_greenhouse"})
    text = PAGE_HEAD + table + "\n\n" + f"Machine: {', '.join(machines) or '–'}; commits: {', '.join(commits) or '–'}.\n"
    with staged_file(path) as temporary:
        temporary.write_text(text)
    return table


def main(bench: Benchmark) -> None:
    from tomato_nerf.errors import InputError
    from tomato_nerf.progress import CONSOLE, progress_bar

    unknown = [k for k in bench.kinds if k not in KINDS]
    if unknown:
        raise InputError(f"unknown capture kind(s) {', '.join(unknown)}", fix=f"use some of {', '.join(KINDS)}")
    bench.output.parent.mkdir(parents=True, exist_ok=True)
    runs = [(k, s) for k in bench.kinds for s in bench.seeds]
    with progress_bar(transient=False) as bar:
        overall = bar.add_task("capture benchmark", total=len(runs))
        for name, seed in runs:
            render = bar.add_task(f"{name} seed {seed}: rendering", total=KINDS[name].views)
            row = run_one(name, seed, bench, progress=lambda done, total: bar.update(render, completed=done))
            bar.remove_task(render)
            with bench.output.open("a") as results:
                results.write(json.dumps(row) + "\n")
            bar.advance(overall)
            CONSOLE.log(
                f"{name} seed {seed}: {row['status']} (exit {row['exit_code']}), registered {row.get('registered', '–')} / "
                f"{row['expected_frames']}, ok {_fmt(row.get('fraction_ok'), '.0%')}, mask IoU {_fmt(row.get('mask_iou_mean'), '.3f')}, "
                f"{row['seconds']:.0f} s" + (f" -- {row['error']}" if row.get("error") else "")
            )
    print(write_page(load_rows(bench.output), bench.table))


if __name__ == "__main__":
    from tomato_nerf.errors import exit_on_user_error

    with exit_on_user_error():
        main(tyro.cli(Benchmark))
