"""Run the plants: on Ray (one task per plant, with its CPU/GPU request) or, without Ray, one after another.

Both paths call :func:`run_plant` (one code path for the work); the driver keeps the records, rewrites the
summary as each plant finishes and drives one progress bar. Plants finished by an earlier run are not
submitted again.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional

from tomato_nerf.batch.manifest import PlantSpec
from tomato_nerf.batch.plant_job import PlantOptions, finished_record, one_line_reason, run_plant
from tomato_nerf.batch.summary import write_summary
from tomato_nerf.progress import CONSOLE, progress_bar


@dataclass(frozen=True)
class RayOptions:
    """Where and how big: ``address`` None (and no RAY_ADDRESS) starts a local instance of ``num_cpus``."""

    address: Optional[str] = None
    num_cpus: Optional[int] = None
    cpus_per_plant: float = 1.0
    gpus_per_plant: float = 0.0


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


class _Tracker:
    """Records by plant name, the summary files and the progress bar, updated as each plant finishes."""

    def __init__(self, output_dir: Path, specs: List[PlantSpec], progress, task):
        self.output_dir, self.names = output_dir, [spec.name for spec in specs]
        self.records: Dict[str, Dict[str, Any]] = {}
        self.progress, self.task = progress, task

    def finish(self, record: Dict[str, Any]) -> None:
        self.records[record["name"]] = record
        write_summary(self.output_dir, self.names, self.records)
        done = sum(r["status"] == "done" for r in self.records.values())
        failed = len(self.records) - done
        self.progress.update(self.task, advance=1, description=f"plants: {done} done, {failed} failed")
        if record["status"] == "failed":
            CONSOLE.log(f"[red]{record['name']}: failed: {record['reason']}[/red]")
        elif not record.get("skipped"):
            CONSOLE.log(f"{record['name']}: done in {record.get('seconds', 0):.0f} s")


def _run(specs: List[PlantSpec], output_dir: Path, body: Callable[[List[PlantSpec], _Tracker], None]) -> Dict[str, Dict[str, Any]]:
    with progress_bar(transient=False) as progress:
        tracker = _Tracker(output_dir, specs, progress, progress.add_task("plants", total=len(specs)))
        todo = []
        for spec in specs:
            earlier = finished_record(output_dir / spec.name)
            if earlier is not None:
                tracker.finish({**earlier, "skipped": True})
            else:
                todo.append(spec)
        if len(todo) < len(specs):
            CONSOLE.log(f"{len(specs) - len(todo)} plant(s) finished by an earlier run: skipped")
        body(todo, tracker)
    return tracker.records


def run_sequential(specs: List[PlantSpec], options: PlantOptions, output_dir: Path) -> Dict[str, Dict[str, Any]]:
    """The plants one after another in this process."""

    def body(todo: List[PlantSpec], tracker: _Tracker) -> None:
        for spec in todo:
            tracker.progress.update(tracker.task, description=f"plants: running {spec.name}")
            tracker.finish(run_plant(spec, options, output_dir))

    return _run(specs, output_dir, body)


def run_on_ray(specs: List[PlantSpec], options: PlantOptions, output_dir: Path, ray_options: RayOptions) -> Dict[str, Dict[str, Any]]:
    """One Ray task per plant; a task lost with its worker (killed, out of memory) is recorded as failed."""
    import ray

    started_here = not ray.is_initialized()
    if started_here:
        if ray_options.address is None and not os.environ.get("RAY_ADDRESS"):
            ray.init(num_cpus=ray_options.num_cpus, include_dashboard=False, log_to_driver=False,
                     object_store_memory=256 * 1024**2)
        else:
            ray.init(address=ray_options.address, log_to_driver=False)
    remote = ray.remote(num_cpus=ray_options.cpus_per_plant, num_gpus=ray_options.gpus_per_plant,
                        max_retries=0)(run_plant)

    def body(todo: List[PlantSpec], tracker: _Tracker) -> None:
        pending = {remote.remote(spec, options, output_dir): spec for spec in todo}
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                spec = pending.pop(ready[0])
                try:
                    record = ray.get(ready[0])
                except Exception as error:  # the worker died: ray's own error, not the plant's
                    record = {"name": spec.name, "status": "failed", "reason": one_line_reason(error), "skipped": False}
                tracker.finish(record)
        finally:
            for ref in pending:
                ray.cancel(ref)

    try:
        return _run(specs, output_dir, body)
    finally:
        if started_here:
            ray.shutdown()
