"""Where a training step's time goes: torch.profiler over a few steps of a registered method.

    python -m benchmarks.profile_step --method tomato-nerf-fast --data SCENE [--steps 5] [--rays 4096]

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
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--rays", type=int, default=4096)
    args = parser.parse_args()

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
    report = f"{args.method}: {seconds:.3f} s/step at {args.rays} rays (profiled)\n{table}"
    print(report)
    out = Path(__file__).parent / "results" / f"profile_{args.method}.txt"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(report)


if __name__ == "__main__":
    main()
