"""The benchmark suite: methods x scenes x budgets, one process per run (``make bench`` calls this).

    python -m benchmarks                          # every block, in order (see benchmarks/suite.py)
    python -m benchmarks --blocks equal-10min ablation --parallel 2
    python -m benchmarks --quick                  # smoke run: every method, one small scene, 20 s each
    python -m benchmarks --methods tomato-nerf-fast nerfacto --scenes lego-100 --budgets 60 180 \\
        --output benchmarks/results/custom.jsonl  # an ad-hoc grid
    python -m benchmarks.report                   # tables and plots from the results files
    python -m benchmarks.redo_cloud RESULTS       # export + compare again where a run's export timed out
    python -m benchmarks.rescore_scales RESULTS   # score single-scale runs at all four scales (kept models)

Every run is ``python -m benchmarks.run_one`` in a fresh process (its peak RSS is its own); with
``--parallel 2`` two runs go side by side with one thread each, so the pair being compared sees the same
load. The next pair starts when the current one has finished *training*: its evaluation and export (not
timed, at low priority) overlap the next pair's training. Runs whose key is already in their results file are skipped (resume after a kill); failed runs
(crash, timeout) get a row with ``"failed": true`` and are retried by the next invocation. Logs go to
.cache/bench_logs/.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Dict, List, Optional, Sequence

from benchmarks.results_rows import load_rows
from benchmarks.run_one_markers import TRAINED_MARKER
from benchmarks.suite import METHODS, RESULTS, Block, RunSpec, blocks, parse_overrides, row_key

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
    if spec.overrides:
        command += ["--set", *spec.set_args()]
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


def run_step_block(results_dir: Path, threads: Optional[int]) -> None:
    """The step-speed benchmark (benchmarks/step_speed.py) on synth-tomato-128 at 4096 rays."""
    command = [sys.executable, "-m", "benchmarks.step_speed", "--scene", "synth-tomato-128", "--rays", "4096"]
    command += ["--steps", "5", "--output", str(results_dir / "step_speed.jsonl")]
    if threads:
        command += ["--threads", str(threads)]
    LOGS.mkdir(parents=True, exist_ok=True)
    with open(LOGS / "step_speed.log", "w") as log:
        subprocess.run(command, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, check=False)


def step_done(results_dir: Path) -> bool:
    """Whether step_speed.jsonl already holds a synth-tomato-128 measurement (resume)."""
    path = results_dir / "step_speed.jsonl"
    return path.exists() and any(row.get("scene") == "synth-tomato-128" for row in load_rows(path))


def pending(block: Block, results_dir: Path) -> List[RunSpec]:
    seen: Dict[str, set] = {}
    out = []
    for spec in block.runs:
        keys = seen.setdefault(spec.results, done_keys(results_dir / spec.results))
        if spec.key not in keys:
            out.append(spec)
    return out


def main(argv: Optional[Sequence[str]] = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--blocks", nargs="*", default=None, help="blocks to run (default: all): step equal-10min ablation long coverage citrus multiscale")
    parser.add_argument("--quick", action="store_true", help="smoke run: every method on synth-tomato-64, 20 s")
    parser.add_argument("--methods", nargs="*", default=None, help=f"ad-hoc grid: methods ({', '.join(METHODS)})")
    parser.add_argument("--scenes", nargs="*", default=None, help="ad-hoc grid: scenes (benchmarks/scenes.py)")
    parser.add_argument("--budgets", nargs="*", type=float, default=None, help="ad-hoc grid: budgets in seconds")
    parser.add_argument("--set", nargs="*", default=[], help="ad-hoc grid: overrides key=value for every run")
    parser.add_argument("--tag", default="", help="ad-hoc grid: tag stored with every run")
    parser.add_argument("--output", type=Path, default=None, help="ad-hoc grid: results file (default results/suite.jsonl)")
    parser.add_argument("--coverage-budget", type=float, default=150.0)
    parser.add_argument("--citrus-budget", type=float, default=150.0)
    parser.add_argument("--parallel", type=int, default=1, choices=(1, 2), help="runs side by side (1 thread each when 2)")
    parser.add_argument("--threads", type=int, default=None, help="torch threads per run (default: all cores; 1 with --parallel 2)")
    parser.add_argument("--results-dir", type=Path, default=RESULTS)
    parser.add_argument("--keep-work", action="store_true", help="keep each run's checkpoints and exported cloud")
    parser.add_argument("--timeout-factor", type=float, default=2.0, help="a run is killed after factor x budget + 20 min")
    parser.add_argument("--skip-tags", nargs="*", default=[], help="leave runs with these tags (e.g. still evaluating elsewhere)")
    parser.add_argument("--skip-methods", nargs="*", default=[], help="leave these methods' runs for a later invocation")
    parser.add_argument("--dry-run", action="store_true", help="list the pending runs and exit")
    args = parser.parse_args(argv)

    if args.methods or args.scenes or args.budgets:
        if not (args.methods and args.scenes and args.budgets):
            parser.error("an ad-hoc grid needs --methods, --scenes and --budgets")
        overrides = tuple(sorted(parse_overrides(args.set).items()))
        results = (args.output.name if args.output else "suite.jsonl")
        if args.output:
            args.results_dir = args.output.parent
        runs = [RunSpec(m, s, b, overrides, args.tag, results) for b in args.budgets for s in args.scenes for m in args.methods]
        todo = [Block("custom", "ad-hoc grid", runs)]
    else:
        todo = blocks(args.quick, args.coverage_budget, args.citrus_budget)
        if args.blocks:
            unknown = set(args.blocks) - {b.name for b in todo}
            if unknown:
                parser.error(f"unknown blocks {sorted(unknown)}; known: {[b.name for b in todo]}")
            todo = [b for b in todo if b.name in args.blocks]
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
    scheduler = Scheduler(args.results_dir, threads, args.keep_work, args.timeout_factor)
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn()) as progress:
        task = progress.add_task("benchmarks", total=total)
        for block, runs in plan:
            if block.kind == "step":
                if step_done(args.results_dir):
                    progress.advance(task)
                    continue
                progress.update(task, description=f"[{block.name}] step speed")
                run_step_block(args.results_dir, args.threads)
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
