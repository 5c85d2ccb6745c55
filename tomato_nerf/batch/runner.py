"""Run the plants: on Ray (one task per plant, with its CPU/GPU/memory request) or, without Ray, one after another.

Both paths call :func:`run_plant` (one code path for the work); the driver keeps the records, rewrites the
summary as each plant finishes and drives one progress view (done / running / failed, elapsed, ETA). Plants
finished by an earlier run are not submitted again.
"""

from __future__ import annotations

import os
import re
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional

from tomato_nerf.batch.manifest import PlantSpec
from tomato_nerf.batch.plant_job import PlantOptions, finished_record, one_line_reason, run_plant, running_marker
from tomato_nerf.batch.resources import PlantRequest
from tomato_nerf.batch.resume import latest_checkpoint, work_dir
from tomato_nerf.batch.summary import write_summary
from tomato_nerf.progress import CONSOLE, progress_bar

_ANSI = re.compile(r"\x1b\[[0-9;]*m")  # Ray colours its task names
POLL_S = 1.0
"""How often the Ray driver refreshes the running count while no plant finishes."""


@dataclass(frozen=True)
class RayOptions:
    """Where: ``address`` None (and no RAY_ADDRESS) starts a local instance of ``num_cpus`` CPUs and
    ``memory_bytes`` of memory for tasks (None: Ray's own default)."""

    address: Optional[str] = None
    num_cpus: Optional[int] = None
    memory_bytes: Optional[int] = None

    @property
    def local(self) -> bool:
        return self.address is None and not os.environ.get("RAY_ADDRESS")


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def connect_ray(ray_options: RayOptions) -> bool:
    """``ray.init`` a local instance or the cluster; True when this call started (so must shut down) Ray."""
    import ray

    if ray.is_initialized():
        return False
    if ray_options.local:
        ray.init(num_cpus=ray_options.num_cpus, _memory=ray_options.memory_bytes, include_dashboard=False,
                 log_to_driver=False, object_store_memory=256 * 1024**2)
    else:
        ray.init(address=ray_options.address, log_to_driver=False)
    return True


class _Tracker:
    """Records by plant name, the summary files and the progress view, updated as plants start and finish."""

    def __init__(self, output_dir: Path, specs: List[PlantSpec], progress):
        self.output_dir, self.names = output_dir, [spec.name for spec in specs]
        self.records: Dict[str, Dict[str, Any]] = {}
        self.progress, self.task, self.running = progress, None, 0

    def start(self, skipped: int) -> None:
        """The bar counts every plant, the skipped ones already complete; rich's ETA then comes from this run's
        plants only (its speed samples start here: one sample now, and a window as long as the batch)."""
        self.progress.speed_estimate_period = 7 * 24 * 3600.0
        self.task = self.progress.add_task(self.description(), total=len(self.names), completed=skipped)
        self.progress.advance(self.task, 0)

    def counts(self) -> Dict[str, int]:
        done = sum(r["status"] == "done" for r in self.records.values())
        return {"done": done, "running": self.running, "failed": len(self.records) - done}

    def description(self) -> str:
        counts = self.counts()
        return f"plants: {counts['done']} done, {counts['running']} running, {counts['failed']} failed"

    def set_running(self, running: int) -> None:
        self.running = running
        if self.task is not None:
            self.progress.update(self.task, description=self.description())

    def finish(self, record: Dict[str, Any], advance: bool = True) -> None:
        self.records[record["name"]] = record
        write_summary(self.output_dir, self.names, self.records)
        if self.task is not None:
            self.progress.update(self.task, advance=1 if advance else 0, description=self.description())
        if record["status"] == "failed":
            CONSOLE.log(f"[red]{record['name']}: failed: {record['reason']}[/red]")
        elif not record.get("skipped"):
            resumed = record.get("resumed_from_step")
            also = f", resumed from step {resumed}" if resumed is not None else ""
            CONSOLE.log(f"{record['name']}: done in {record.get('seconds', 0):.0f} s{also}")


def _run(specs: List[PlantSpec], output_dir: Path, body: Callable[[List[PlantSpec], _Tracker], None]) -> Dict[str, Dict[str, Any]]:
    with progress_bar(transient=False) as progress:
        tracker = _Tracker(output_dir, specs, progress)
        todo = []
        for spec in specs:
            earlier = finished_record(output_dir / spec.name)
            if earlier is not None:
                tracker.finish({**earlier, "skipped": True}, advance=False)
            else:
                todo.append(spec)
        tracker.start(len(specs) - len(todo))
        if len(todo) < len(specs):
            CONSOLE.log(f"{len(specs) - len(todo)} plant(s) finished by an earlier run: skipped")
        resumable = [spec.name for spec in todo if latest_checkpoint(work_dir(output_dir, spec.name) / "runs")]
        if resumable:
            CONSOLE.log(f"{len(resumable)} plant(s) interrupted earlier continue from their last checkpoint: "
                        + ", ".join(resumable))
        body(todo, tracker)
    return tracker.records


def run_sequential(specs: List[PlantSpec], options: PlantOptions, output_dir: Path) -> Dict[str, Dict[str, Any]]:
    """The plants one after another in this process."""

    def body(todo: List[PlantSpec], tracker: _Tracker) -> None:
        for spec in todo:
            tracker.set_running(1)
            record = run_plant(spec, options, output_dir)
            tracker.running = 0
            tracker.finish(record)

    return _run(specs, output_dir, body)


def lost_task_reason(error: BaseException, output_dir: Path, name: str) -> str:
    """Ray's one line for a task lost with its worker, and what the rerun will do with what it left."""
    found = latest_checkpoint(work_dir(output_dir, name) / "runs")
    then = f"the rerun resumes from its checkpoint at step {found[1]}" if found else "the rerun starts it again"
    return f"{_ANSI.sub('', one_line_reason(error))} ({then})"


def run_on_ray(specs: List[PlantSpec], options: PlantOptions, output_dir: Path,
               requests: Dict[str, PlantRequest]) -> Dict[str, Dict[str, Any]]:
    """One Ray task per plant with its request (Ray must be initialised: :func:`connect_ray`); a task lost with
    its worker (killed, out of memory) is recorded as failed, and its work folder stays for the rerun."""
    import ray

    remote = ray.remote(max_retries=0)(run_plant)
    run_id = uuid.uuid4().hex

    def running(pending: Dict[Any, PlantSpec]) -> int:
        count = 0
        for spec in pending.values():
            try:
                count += running_marker(output_dir, spec.name).read_text() == run_id
            except OSError:
                pass
        return count

    def body(todo: List[PlantSpec], tracker: _Tracker) -> None:
        pending = {remote.options(**requests[spec.name].ray_options()).remote(spec, options, output_dir, run_id): spec
                   for spec in todo}
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=POLL_S)
                for ref in ready:
                    spec = pending.pop(ref)
                    try:
                        record = ray.get(ref)
                    except Exception as error:  # the worker died: ray's own error, not the plant's
                        reason = lost_task_reason(error, output_dir, spec.name)
                        record = {"name": spec.name, "status": "failed", "reason": reason, "skipped": False}
                        running_marker(output_dir, spec.name).unlink(missing_ok=True)
                    tracker.running = running(pending)
                    tracker.finish(record)
                if not ready:
                    tracker.set_running(running(pending))
        finally:
            for ref in pending:
                ray.cancel(ref)

    return _run(specs, output_dir, body)
