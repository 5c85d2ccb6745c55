"""The benchmark suite: methods x scenes x budgets, one process per run (``make bench`` calls this).

    python -m benchmarks                          # every block, in order (configs/benchmarks/suite.yaml)
    python -m benchmarks --blocks equal-10min ablation --parallel 2
    python -m benchmarks --quick                  # smoke run: every method, one small scene, 20 s each
    python -m benchmarks --methods tomato-nerf-fast nerfacto --scenes lego-100 --budgets 60 180 \\
        --output benchmarks/results/custom.jsonl  # an ad-hoc grid
    python -m benchmarks.report                   # tables and plots from the results files
    python -m benchmarks.redo_cloud RESULTS       # export + compare again where a run's export timed out
    python -m benchmarks.rescore_scales RESULTS   # score single-scale runs at all four scales (kept models)

Every run is ``python -m benchmarks.run_one`` in a fresh process (its peak RSS is its own); with
``--parallel 2`` two runs go side by side with one thread each, so the pair being compared sees the same
load. The next run starts when the current one has finished (with ``--overlap-untimed``, once it has
finished *training*: its evaluation and export, not timed, at low priority, overlap the next pair's training). Runs whose key is already in their results file are skipped (resume after a kill); failed runs
(crash, timeout) get a row with ``"failed": true`` and are retried by the next invocation. Logs go to
.cache/bench_logs/.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from dataclasses import dataclass, field
from typing import Dict, List, Literal, Optional, Sequence

from benchmarks.results_rows import load_rows
from benchmarks.run_one_markers import TRAINED_MARKER
from benchmarks.suite import RESULTS, SUITE_YAML, Block, RunSpec, blocks, load_suite, row_key
from benchmarks.yaml_config import Scalar
from tomato_nerf.errors import InputError, exit_on_user_error

REPO = Path(__file__).resolve().parents[1]
LOGS = REPO / ".cache" / "bench_logs"
WORK = REPO / ".cache" / "bench_runs"


def done_keys(path: Path) -> set:
    """Keys of the finished (or diverged) runs in a results file; failed runs are not 'done'."""
    if not path.exists():
        return set()
    return {row_key(row) for row in load_rows(path) if not row.get("failed")}


def _slug(spec: RunSpec) -> str:
    text = f"{spec.method}_{spec.scene}_{spec.budget_s:g}s_{spec.tag or 'default'}"
    return "".join(c if c.isalnum() or c in "-_." else "-" for c in text)


def _command(spec: RunSpec, output: Path, threads: Optional[int], work: Path) -> List[str]:
    command = [sys.executable, "-m", "benchmarks.run_one", "--method", spec.method, "--scene", spec.scene]
    command += ["--budget-s", f"{spec.budget_s:g}", "--output", str(output), "--work-dir", str(work)]
    if threads:
        command += ["--threads", str(threads)]
    if spec.tag:
        command += ["--tag", spec.tag]
    if spec.export_points:
        command += ["--export-points", str(spec.export_points)]
    command += spec.override_args()
    return command


def _failure_row(spec: RunSpec, returncode: int, log: Path, seconds: float) -> dict:
    tail = log.read_text(errors="replace").splitlines()[-5:] if log.exists() else []
    return {
        "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "method": spec.method,
        "overrides": dict(spec.overrides),
        "tag": spec.tag,
        "scene": spec.scene,
        "budget_s": spec.budget_s,
        "failed": True,
        "diverged": False,
        "returncode": returncode,
        "wall_seconds": seconds,
        "error": " | ".join(tail)[-800:],
        "log": str(log),
    }


def _has_errors(output: Path, spec: RunSpec) -> bool:
    """Whether the run's row says its evaluation or export failed (its work folder is then kept to redo them)."""
    rows = load_rows(output) if output.exists() else []
    mine = [row for row in rows if row_key(row) == spec.key]
    return not mine or any(key in mine[-1] for key in ("eval_error", "export_error"))


class Scheduler:
    """Starts groups of runs; the next group starts once every run of the current one has *trained*.

    A run's evaluation and export (untimed, at low priority: see run_one) overlap the next group's timed
    training; at most ``max_untimed`` such tails are kept, older ones are waited for first.
    """

    def __init__(self, results_dir: Path, threads: Optional[int], keep_work: bool, timeout_factor: float, max_untimed: int = 3):
        self.results_dir, self.threads, self.keep_work = results_dir, threads, keep_work
        self.timeout_factor, self.max_untimed = timeout_factor, max_untimed
        self.running: List[tuple] = []

    def _finish(self, item: tuple, block: bool) -> bool:
        spec, proc, handle, log, work, output, started = item
        limit = spec.budget_s * self.timeout_factor + 1800.0  # set-up, evaluation and export come on top of the budget
        if not block and proc.poll() is None and time.time() - started < limit:
            return False
        try:
            returncode = proc.wait(timeout=max(limit - (time.time() - started), 1.0))
        except subprocess.TimeoutExpired:
            proc.kill()
            returncode = proc.wait()
        handle.close()
        if returncode != 0:
            output.parent.mkdir(parents=True, exist_ok=True)
            with open(output, "a") as out:
                out.write(json.dumps(_failure_row(spec, returncode, log, time.time() - started)) + "\n")
        if not self.keep_work and returncode == 0 and not _has_errors(output, spec):
            shutil.rmtree(work, ignore_errors=True)
        return True

    def reap(self) -> None:
        self.running = [item for item in self.running if not self._finish(item, block=False)]

    def run_group(self, group: Sequence[RunSpec]) -> None:
        """Start ``group``; return when each of its runs has finished training (or exited)."""
        self.reap()
        while len(self.running) > self.max_untimed:
            self._finish(self.running.pop(0), block=True)
        LOGS.mkdir(parents=True, exist_ok=True)
        mine = []
        for spec in group:
            output = self.results_dir / spec.results
            work = WORK / f"{_slug(spec)}-{os.getpid()}"
            log = LOGS / f"{_slug(spec)}.log"
            handle = open(log, "w")
            env = dict(os.environ, OMP_NUM_THREADS=str(self.threads or os.cpu_count() or 1), PYTHONUNBUFFERED="1")
            command = _command(spec, output, self.threads, work)
            proc = subprocess.Popen(command, cwd=REPO, stdout=handle, stderr=subprocess.STDOUT, env=env)
            mine.append((spec, proc, handle, log, work, output, time.time()))
        for item in mine:
            spec, proc, _, _, work, _, started = item
            limit = spec.budget_s * self.timeout_factor + 1800.0
            while proc.poll() is None and not (work / TRAINED_MARKER).exists() and time.time() - started < limit:
                time.sleep(2.0)
        self.running += mine

    def wait_all(self) -> None:
        for item in self.running:
            self._finish(item, block=True)
        self.running = []


def run_step_block(block: Block, results_dir: Path, threads: Optional[int]) -> None:
    """The step-speed benchmark (benchmarks/step_speed.py) on the block's scene, rays and steps."""
    config = block.config
    command = [sys.executable, "-m", "benchmarks.step_speed", "--scene", config.scene, "--rays", str(config.rays)]
    command += ["--steps", str(config.steps), "--output", str(results_dir / config.results)]
    if threads:
        command += ["--threads", str(threads)]
    LOGS.mkdir(parents=True, exist_ok=True)
    with open(LOGS / "step_speed.log", "w") as log:
        subprocess.run(command, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, check=False)


def step_done(block: Block, results_dir: Path) -> bool:
    """Whether the block's results file already holds a measurement on its scene (resume)."""
    path = results_dir / block.config.results
    return path.exists() and any(row.get("scene") == block.config.scene for row in load_rows(path))


def pending(block: Block, results_dir: Path) -> List[RunSpec]:
    seen: Dict[str, set] = {}
    out = []
    for spec in block.runs:
        keys = seen.setdefault(spec.results, done_keys(results_dir / spec.results))
        if spec.key not in keys:
            out.append(spec)
    return out


@dataclass
class BenchmarksCommand:
    """python -m benchmarks: the blocks of configs/benchmarks/suite.yaml, or an ad-hoc grid."""

    blocks: Optional[List[str]] = None
    """blocks to run (default: all, in the suite file's order)"""
    quick: bool = False
    """smoke run: the suite file's quick block (every method on synth-tomato-64, 20 s)"""
    methods: Optional[List[str]] = None
    """ad-hoc grid: methods (those of the suite file, or any registered one)"""
    scenes: Optional[List[str]] = None
    """ad-hoc grid: scenes (configs/benchmarks/scenes.yaml)"""
    budgets: Optional[List[float]] = None
    """ad-hoc grid: budgets in seconds"""
    overrides: Dict[str, Scalar] = field(default_factory=dict)
    """ad-hoc grid: fields set on every run, NAME VALUE pairs (model field, or datamanager.NAME)"""
    tag: str = ""
    """ad-hoc grid: tag stored with every run"""
    output: Optional[Path] = None
    """ad-hoc grid: results file (default results/suite.jsonl)"""
    coverage_budget: Optional[float] = None
    """the coverage block's budget in seconds (default: the suite file's)"""
    citrus_budget: Optional[float] = None
    """the citrus block's budget in seconds (default: the suite file's)"""
    parallel: Literal[1, 2] = 1
    """runs side by side (1 thread each when 2)"""
    threads: Optional[int] = None
    """torch threads per run (default: all cores; 1 with --parallel 2)"""
    results_dir: Path = RESULTS
    keep_work: bool = False
    """keep each run's checkpoints and exported cloud"""
    overlap_untimed: bool = False
    """start the next runs while earlier ones evaluate / export (at low priority). Off by default: on 2 cores the
    timed run's OpenMP threads stall whenever anything else runs, niced or not (measured: a 256 px
    tomato-nerf-fast run went from 0.5 s to 3-4 s a step beside a nice-10 export: 264 steps in 10 minutes)"""
    timeout_factor: float = 2.0
    """a run is killed after factor x budget + 30 min"""
    skip_tags: List[str] = field(default_factory=list)
    """leave runs with these tags (e.g. still evaluating elsewhere)"""
    skip_methods: List[str] = field(default_factory=list)
    """leave these methods' runs for a later invocation"""
    dry_run: bool = False
    """list the pending runs and exit"""
    suite: Path = SUITE_YAML
    """the suite file"""


def plan_blocks(args: BenchmarksCommand) -> List[Block]:
    """The blocks ``args`` asks for: an ad-hoc grid, the quick block, or (some of) the suite file's."""
    if args.methods or args.scenes or args.budgets:
        if not (args.methods and args.scenes and args.budgets):
            raise InputError("an ad-hoc grid needs --methods, --scenes and --budgets")
        overrides = tuple(sorted(args.overrides.items()))
        results = args.output.name if args.output else "suite.jsonl"
        if args.output:
            args.results_dir = args.output.parent
        runs = [RunSpec(m, s, b, overrides, args.tag, results) for b in args.budgets for s in args.scenes for m in args.methods]
        return [Block("custom", "ad-hoc grid", runs)]
    budgets = {name: value for name, value in (("coverage", args.coverage_budget), ("citrus", args.citrus_budget)) if value is not None}
    todo = blocks(args.quick, budgets, load_suite(args.suite))
    if args.blocks:
        unknown = set(args.blocks) - {b.name for b in todo}
        if unknown:
            raise InputError(f"unknown blocks {sorted(unknown)}; known: {[b.name for b in todo]}", args.suite)
        todo = [b for b in todo if b.name in args.blocks]
    return todo


def main(argv: Optional[Sequence[str]] = None) -> None:
    import tyro

    args = tyro.cli(BenchmarksCommand, args=argv, description=__doc__)
    with exit_on_user_error():
        todo = plan_blocks(args)
    threads = 1 if args.parallel == 2 else args.threads

    plan = [(block, [s for s in pending(block, args.results_dir) if s.method not in args.skip_methods and s.tag not in args.skip_tags]) for block in todo]
    if args.dry_run:
        for block, runs in plan:
            print(f"{block.name}: {block.description}" + ("" if block.kind == "runs" else " (step benchmark)"))
            for spec in runs:
                print(f"  {spec.label} -> {spec.results}")
        return

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    total = sum(len(runs) if block.kind == "runs" else 1 for block, runs in plan)
    scheduler = Scheduler(args.results_dir, threads, args.keep_work, args.timeout_factor, 3 if args.overlap_untimed else 0)
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn()) as progress:
        task = progress.add_task("benchmarks", total=total)
        for block, runs in plan:
            if block.kind == "step":
                if step_done(block, args.results_dir):
                    progress.advance(task)
                    continue
                progress.update(task, description=f"[{block.name}] step speed")
                run_step_block(block, args.results_dir, args.threads)
                progress.advance(task)
                continue
            for start in range(0, len(runs), args.parallel):
                group = runs[start : start + args.parallel]
                progress.update(task, description=f"[{block.name}] " + " | ".join(s.label for s in group))
                scheduler.run_group(group)
                progress.advance(task, len(group))
        progress.update(task, description="waiting for the last evaluations and exports")
        scheduler.wait_all()
    print("done; tables and plots: python -m benchmarks.report")


if __name__ == "__main__":
    main()
