"""Where a training step's time goes: torch.profiler over a few steps of a registered method.

    python -m benchmarks.profile_step --method tomato-nerf-fast --scene synth-tomato-128 [--steps 5] [--rays 4096] [--threads 1]

Prints the top operators by self CPU time and writes them to benchmarks/results/profile_<method>.txt.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from benchmarks.harness import StepRunner, build_pipeline


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--method", default="tomato-nerf-fast")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--data", type=Path, help="a nerfstudio-data folder")
    source.add_argument("--scene", help="a benchmark scene (configs/benchmarks/scenes.yaml)")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--rays", type=int, default=4096)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.scene:
        from benchmarks.scenes import get_scene

        args.data = get_scene(args.scene).path

    _, pipeline = build_pipeline(args.method, args.data, args.rays)
    step = StepRunner(pipeline)
    step()  # warm-up
    from torch.profiler import ProfilerActivity, profile

    start = time.perf_counter()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(args.steps):
            step()
    seconds = (time.perf_counter() - start) / args.steps
    table = prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=25)
    import os

    report = (
        f"{args.method} on {args.scene or args.data}: {seconds:.3f} s/step at {args.rays} rays (profiled), "
        f"{torch.get_num_threads()} torch thread(s), load average {os.getloadavg()[0]:.1f}\n{table}"
    )
    print(report)
    out = Path(__file__).parent / "results" / f"profile_{args.method}.txt"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(report)


if __name__ == "__main__":
    main()
