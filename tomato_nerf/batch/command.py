"""``tomato-nerf batch MANIFEST --output-dir OUT``: every plant of the manifest, each into ``OUT/<name>/``."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Literal, Optional

import tyro
from typing_extensions import Annotated

from tomato_nerf.errors import InputError


@dataclass
class Batch:
    """Reconstruct many plants: one manifest row each (name, scene | images | video, truth, method, budget_s).

    Writes OUT/<name>/ per plant (scene, run, eval.json, export/, compare/, done.json) and OUT/summary.csv +
    summary.md, rewritten as each plant finishes. Runs on Ray when installed (`pip install tomato_nerf[batch]`),
    else one plant after another. A rerun skips the finished plants and retries the failed ones.
    """

    manifest: Annotated[tyro.conf.Positional[Path], tyro.conf.arg(metavar="MANIFEST")]
    """YAML (a list of mappings) or CSV (a header row) of plants; relative paths are from its folder."""
    output_dir: Path = Path("batch_output")
    """Where the plant folders and the summary go."""
    method: str = "tomato-nerf-fast"
    """Method for the plants whose row names none."""
    budget_s: float = 600.0
    """Training wall-clock cap per plant (seconds) where the row gives no budget_s."""
    max_iterations: Optional[int] = None
    """Training iterations per plant (None: the method's own)."""
    rays_per_batch: Optional[int] = None
    """Rays per training step (None: the method's own)."""
    num_points: int = 30_000
    """Points in each exported cloud."""
    engine: Literal["auto", "ray", "sequential"] = "auto"
    """auto: Ray when installed, else sequential."""
    address: Optional[str] = None
    """A Ray cluster (e.g. ray://head:10001; RAY_ADDRESS works too); none starts a local instance."""
    parallel: int = 1
    """Local Ray instance: plants at a time (its CPUs are cpus-per-plant x parallel)."""
    cpus_per_plant: Optional[float] = None
    """CPUs each plant's Ray task asks for (default: all cores / --parallel)."""
    gpus_per_plant: Optional[float] = None
    """GPUs each plant's Ray task asks for (default: 1 when this machine has a GPU, else 0)."""

    def _check(self):
        from nerfstudio.configs.method_configs import all_methods

        from tomato_nerf.batch.manifest import load_manifest
        from tomato_nerf.validation import check_output_dir

        if self.parallel < 1 or self.num_points < 100 or self.budget_s <= 0:
            raise InputError("--parallel >= 1, --num-points >= 100 and --budget-s > 0 are needed")
        if self.max_iterations is not None and self.max_iterations < 1:
            raise InputError("--max-iterations must be >= 1")
        if self.method not in all_methods:
            raise InputError(f"unknown method {self.method!r}", fix=f"use one of {', '.join(sorted(all_methods))}")
        specs = load_manifest(self.manifest, known_methods=list(all_methods))
        check_output_dir(self.output_dir)
        if self.output_dir.exists() and not self.output_dir.is_dir():
            raise InputError("is not a folder", path=self.output_dir, fix="choose another --output-dir")
        return specs

    def main(self) -> Dict[str, dict]:
        from tomato_nerf.batch.plant_job import PlantOptions
        from tomato_nerf.batch.runner import RayOptions, ray_available, run_on_ray, run_sequential
        from tomato_nerf.progress import CONSOLE

        specs = self._check()
        output_dir = self.output_dir.expanduser().resolve()
        options = PlantOptions(self.method, self.budget_s, self.max_iterations, self.rays_per_batch, self.num_points)
        use_ray = self.engine == "ray" or (self.engine == "auto" and ray_available())
        if self.engine == "ray" and not ray_available():
            raise InputError("--engine ray needs Ray", fix="pip install 'tomato_nerf[batch]', or use --engine sequential")
        if use_ray:
            import torch

            local = self.address is None and not os.environ.get("RAY_ADDRESS")
            cores = os.cpu_count() or 1
            cpus = self.cpus_per_plant if self.cpus_per_plant is not None else max(cores // self.parallel, 1)
            gpus = self.gpus_per_plant if self.gpus_per_plant is not None else float(torch.cuda.is_available())
            ray_options = RayOptions(self.address, max(math.ceil(cpus * self.parallel), 1) if local else None, cpus, gpus)
            where = "a local Ray instance" if local else f"the Ray cluster at {self.address or os.environ['RAY_ADDRESS']}"
            CONSOLE.log(f"{len(specs)} plants on {where}, {cpus:g} CPU(s) and {gpus:g} GPU(s) per plant")
            records = run_on_ray(specs, options, output_dir, ray_options)
        else:
            if self.engine == "auto":
                CONSOLE.log("Ray is not installed (pip install 'tomato_nerf[batch]'): running the plants one after another")
            records = run_sequential(specs, options, output_dir)
        failed = sum(record["status"] == "failed" for record in records.values())
        CONSOLE.print(f"{len(records) - failed} of {len(records)} plants done; summary: {output_dir / 'summary.md'}")
        return records
