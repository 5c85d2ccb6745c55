"""``tomato-nerf batch MANIFEST --output-dir OUT``: every plant of the manifest, each into ``OUT/<name>/``."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Literal, Optional

import tyro
from typing_extensions import Annotated

from tomato_nerf.checks.output_dir import check_output_dir
from tomato_nerf.errors import InputError


@dataclass
class Batch:
    """Reconstruct many plants: one manifest row each (name, scene | images | video, truth, method, budget_s).

    Writes OUT/<name>/ per plant (scene, run, eval.json, export/, compare/, done.json) and OUT/summary.csv +
    summary.md, rewritten as each plant finishes. Runs on Ray when installed (`pip install tomato_nerf[batch]`),
    else one plant after another. A rerun skips the finished plants, continues the interrupted ones from their last
    checkpoint and retries the failed ones. See docs/batch.md.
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
    steps_per_save: Optional[int] = None
    """Checkpoint every this many training steps (None: the method's own); a killed plant resumes from the last."""
    engine: Literal["auto", "ray", "sequential"] = "auto"
    """auto: Ray when installed, else sequential."""
    address: Optional[str] = None
    """A Ray cluster (e.g. ray://head:10001; RAY_ADDRESS works too); none starts a local instance."""
    parallel: Optional[int] = None
    """Local Ray instance: plants at a time (None: as many as fit the cores, the memory and the GPUs)."""
    cpus_per_plant: Optional[float] = None
    """CPUs each plant's Ray task asks for (default: local, the cores / plants at a time; a cluster, 1)."""
    gpus_per_plant: Optional[float] = None
    """GPUs each plant's Ray task asks for (default: 1 where there are GPUs, else 0)."""
    memory_per_plant_gb: Optional[float] = None
    """Memory each plant's Ray task asks for (default: an estimate from the method and the scene's pixels)."""

    def _check(self):
        from nerfstudio.configs.method_configs import all_methods

        from tomato_nerf.batch.manifest import load_manifest

        if (self.parallel is not None and self.parallel < 1) or self.num_points < 100 or self.budget_s <= 0:
            raise InputError("--parallel >= 1, --num-points >= 100 and --budget-s > 0 are needed")
        if self.max_iterations is not None and self.max_iterations < 1:
            raise InputError("--max-iterations must be >= 1")
        if self.steps_per_save is not None and self.steps_per_save < 1:
            raise InputError("--steps-per-save must be >= 1")
        if self.memory_per_plant_gb is not None and not self.memory_per_plant_gb > 0:
            raise InputError("--memory-per-plant-gb must be > 0")
        if self.method not in all_methods:
            raise InputError(f"unknown method {self.method!r}", fix=f"use one of {', '.join(sorted(all_methods))}")
        specs = load_manifest(self.manifest, known_methods=list(all_methods))
        check_output_dir(self.output_dir)
        if self.output_dir.exists() and not self.output_dir.is_dir():
            raise InputError("is not a folder", path=self.output_dir, fix="choose another --output-dir")
        return specs

    def main(self) -> Dict[str, dict]:
        from tomato_nerf.batch.growth import write_growth
        from tomato_nerf.batch.plant_job import PlantOptions
        from tomato_nerf.batch.runner import ray_available, run_sequential
        from tomato_nerf.progress import CONSOLE

        specs = self._check()
        output_dir = self.output_dir.expanduser().resolve()
        options = PlantOptions(self.method, self.budget_s, self.max_iterations, self.rays_per_batch, self.num_points,
                               self.steps_per_save)
        use_ray = self.engine == "ray" or (self.engine == "auto" and ray_available())
        if self.engine == "ray" and not ray_available():
            raise InputError("--engine ray needs Ray", fix="pip install 'tomato_nerf[batch]', or use --engine sequential")
        if use_ray:
            records = self._on_ray(specs, options, output_dir)
        else:
            if self.engine == "auto":
                CONSOLE.log("Ray is not installed (pip install 'tomato_nerf[batch]'): running the plants one after another")
            records = run_sequential(specs, options, output_dir)
        failed = sum(record["status"] == "failed" for record in records.values())
        CONSOLE.print(f"{len(records) - failed} of {len(records)} plants done; summary: {output_dir / 'summary.md'}")
        if write_growth(output_dir, specs, records):
            CONSOLE.print(f"growth between visits: {output_dir / 'growth.md'}")
        return records

    def _on_ray(self, specs, options, output_dir: Path) -> Dict[str, dict]:
        """Size the tasks (and a local instance: :func:`plan_local`), connect, run, and shut down what we started."""
        import ray
        import torch

        from tomato_nerf.batch import resources
        from tomato_nerf.batch.runner import RayOptions, connect_ray, run_on_ray
        from tomato_nerf.progress import CONSOLE

        methods = {spec.name: spec.method or self.method for spec in specs}
        pixels = {spec.name: resources.spec_megapixels(spec) for spec in specs}
        estimate = max(self.memory_per_plant_gb or resources.plant_memory_gb(methods[s.name], pixels[s.name])
                       for s in specs)
        address = self.address or os.environ.get("RAY_ADDRESS")
        if address is None:
            plan = resources.plan_local(os.cpu_count() or 1, resources.available_memory_bytes(),
                                        torch.cuda.device_count(), estimate, self.parallel, self.cpus_per_plant,
                                        self.gpus_per_plant)
            ray_options = RayOptions(None, plan.num_cpus, plan.memory_bytes)
            cpus, gpus, cap = plan.cpus, plan.gpus, plan.memory_bytes
            where = (f"a local Ray instance, {plan.parallel} at a time (limited by {plan.limited_by}; "
                     f"{plan.memory_bytes / resources.GIB:.1f} GB for plants)")
        else:
            ray_options, cap, where = RayOptions(self.address), None, f"the Ray cluster at {address}"
        started = connect_ray(ray_options)
        try:
            if address is not None:
                cluster_gpus = ray.cluster_resources().get("GPU", 0)
                cpus = self.cpus_per_plant if self.cpus_per_plant is not None else 1.0
                gpus = self.gpus_per_plant if self.gpus_per_plant is not None else float(cluster_gpus > 0)
            requests = {spec.name: resources.request_for(methods[spec.name], pixels[spec.name], cpus, gpus,
                                                         self.memory_per_plant_gb, cap) for spec in specs}
            CONSOLE.log(f"{len(specs)} plants on {where}; each asks for {cpus:g} CPU(s), {gpus:g} GPU(s) and up to "
                        f"{max(r.memory_bytes for r in requests.values()) / resources.GIB:.1f} GB")
            nodes = [node["Resources"] for node in ray.nodes() if node.get("Alive")]
            unfit = [name for name, request in requests.items() if not resources.fits_some_node(request, nodes)]
            if unfit:
                CONSOLE.log(f"[yellow]no node of this Ray cluster has room for {', '.join(unfit)} now: they wait "
                            "for one (an autoscaler may add it); see --cpus/--gpus/--memory-per-plant-gb[/yellow]")
            return run_on_ray(specs, options, output_dir, requests)
        finally:
            if started:
                ray.shutdown()
