"""What each plant's Ray task asks for (CPUs, GPUs, memory), and how many plants fit this machine at once.

Memory per plant is the peak resident memory measured for the whole chain (train, eval, export, compare) on
the benchmark scenes (benchmarks/results/*.jsonl, ``peak_rss_mib``; 2-core CPU, torch 2.14), grown with the
scene's pixel count: ``peak_gb + gb_per_mpx * max(0, Mpx - at_mpx)`` times :data:`HEADROOM`, where Mpx is the
training images' pixels in millions. ``--memory-per-plant-gb`` replaces the estimate.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Optional, Sequence, Tuple

GIB = 1024**3
HEADROOM = 1.25
"""The measured peaks come from single runs; a quarter more keeps a plant clear of Ray's out-of-memory killer."""
USABLE_MEMORY_FRACTION = 0.8
"""Share of this machine's available memory a local instance may hand to plants (the rest: driver, Ray, OS)."""

MEASURED_PEAK: Dict[str, Tuple[float, float, float]] = {
    # method: (peak GB, at Mpx, GB per extra Mpx). Peaks: the largest peak_rss_mib over the measured scenes;
    # slopes: lego-100 (1.0 Mpx) -> lego-200 (4.0 Mpx) of coverage.jsonl.
    "tomato-nerf-fast": (2.48, 1.64, 0.21),  # redesign_check.jsonl, synth-tomato-128 (100 x 128^2 px), 10 min
    "tomato-nerf": (3.50, 3.81, 0.44),  # coverage.jsonl, fern (20 x 504x378 px)
    "tomato-nerf-big": (10.53, 3.81, 1.05),  # coverage.jsonl, fern
    "nerfacto": (9.75, 1.64, 0.06),  # coverage.jsonl, synth-cherry-128
    "tiny-nerf": (2.26, 0.20, 0.21),  # tiny_nerf_readme.jsonl, synth-tomato-64 (48 x 64^2 px); slope: the fast one's
}
UNKNOWN_METHOD = "tomato-nerf-big"
"""Methods without a measurement are sized as the largest measured one of ours."""


def scene_megapixels(scene: Path) -> Optional[float]:
    """Training pixels of a nerfstudio-data scene in millions (frames x w x h from transforms.json), or None."""
    try:
        meta = json.loads((Path(scene) / "transforms.json").read_text())
        frames = meta["frames"]
        return sum(int(f.get("w", meta.get("w", 0))) * int(f.get("h", meta.get("h", 0))) for f in frames) / 1e6
    except (OSError, ValueError, KeyError, TypeError):
        return None


def spec_megapixels(spec) -> Optional[float]:
    """A manifest row's training pixels (millions): a scene's from transforms.json; an image folder's from its
    first image's size times the image count; a video's are unknown before process-data (None)."""
    if spec.source_kind == "scene":
        return scene_megapixels(spec.source)
    if spec.source_kind == "images":
        from PIL import Image

        images = sorted(p for p in Path(spec.source).iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))
        try:
            with Image.open(images[0]) as first:
                return len(images) * first.width * first.height / 1e6
        except (IndexError, OSError):
            return None
    return None


def available_memory_bytes() -> int:
    """This machine's available memory (psutil, installed with Ray)."""
    import psutil

    return int(psutil.virtual_memory().available)


def plant_memory_gb(method: str, megapixels: Optional[float] = None) -> float:
    """Estimated peak memory of one plant (GB), rounded up to 0.5 GB; ``megapixels`` None: the measured scene's."""
    peak, at_mpx, slope = MEASURED_PEAK.get(method, MEASURED_PEAK[UNKNOWN_METHOD])
    grown = peak + slope * max(0.0, (megapixels if megapixels is not None else at_mpx) - at_mpx)
    return math.ceil(grown * HEADROOM * 2) / 2


@dataclass(frozen=True)
class PlantRequest:
    """One plant's Ray task options: ``num_cpus``, ``num_gpus`` and ``memory`` (bytes)."""

    cpus: float
    gpus: float
    memory_bytes: int

    def ray_options(self) -> Dict[str, float]:
        return {"num_cpus": self.cpus, "num_gpus": self.gpus, "memory": self.memory_bytes}


@dataclass(frozen=True)
class LocalPlan:
    """A local Ray instance: ``parallel`` plants at a time, each with ``cpus`` / ``gpus``; the instance's totals."""

    parallel: int
    cpus: float
    gpus: float
    num_cpus: int
    num_gpus: int
    memory_bytes: int
    limited_by: str
    """What capped ``parallel``: "cores", "memory", "gpus" or "--parallel"."""


def plan_local(
    cores: int,
    available_memory_bytes: int,
    gpus: int,
    memory_per_plant_gb: float,
    parallel: Optional[int] = None,
    cpus_per_plant: Optional[float] = None,
    gpus_per_plant: Optional[float] = None,
) -> LocalPlan:
    """How many plants at once on this machine: ``min(cores / cpus, usable memory / memory per plant, GPUs / gpus)``.

    usable memory = :data:`USABLE_MEMORY_FRACTION` x available. Without ``cpus_per_plant`` a plant starts from one
    core (two plants on one core each beat one on two: benchmarks/results/batch.jsonl) and gets the cores that the
    memory or GPU limit leaves over (``cores // parallel``). A given ``parallel`` is kept (at least 1); the memory
    request then still lets Ray run only as many as fit. The instance gets ``cpus x parallel`` CPUs and all the
    usable memory, so a plant never asks for more than the instance has.
    """
    usable = int(available_memory_bytes * USABLE_MEMORY_FRACTION)
    per_plant = int(memory_per_plant_gb * GIB)
    gpus_each = gpus_per_plant if gpus_per_plant is not None else (1.0 if gpus > 0 else 0.0)
    limits = {"cores": math.floor(cores / (cpus_per_plant or 1.0)), "memory": usable // max(per_plant, 1)}
    if gpus_each > 0:
        limits["gpus"] = math.floor(gpus / gpus_each)
    if parallel is not None:
        chosen, limited_by = max(parallel, 1), "--parallel"
    else:
        limited_by = min(limits, key=lambda key: limits[key])
        chosen = max(min(limits.values()), 1)
    cpus = cpus_per_plant if cpus_per_plant is not None else float(max(cores // chosen, 1))
    num_cpus = max(math.ceil(cpus * chosen), 1)
    return LocalPlan(chosen, cpus, gpus_each, num_cpus, gpus, max(usable, per_plant), limited_by)


def request_for(method: str, megapixels: Optional[float], cpus: float, gpus: float,
                memory_per_plant_gb: Optional[float] = None, cap_bytes: Optional[int] = None) -> PlantRequest:
    """The task options of one plant: the estimate (or the given GB), at most ``cap_bytes`` (a local instance's
    memory, so no task waits for memory the instance will never have)."""
    gb = memory_per_plant_gb if memory_per_plant_gb is not None else plant_memory_gb(method, megapixels)
    memory = int(gb * GIB)
    return PlantRequest(cpus, gpus, min(memory, cap_bytes) if cap_bytes is not None else memory)


def fits_some_node(request: PlantRequest, nodes: Sequence[Dict[str, float]]) -> bool:
    """Whether one node's total resources (Ray's ``CPU`` / ``GPU`` / ``memory``) hold the whole request."""
    return any(node.get("CPU", 0) >= request.cpus and node.get("GPU", 0) >= request.gpus
               and node.get("memory", 0) >= request.memory_bytes for node in nodes)
