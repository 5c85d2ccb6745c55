"""One training step of tomato-nerf-fast (and friends) against nerfacto: same scene, same rays, same run.

    python -m benchmarks.step_speed --scene synth-tomato-128 [--rays 4096] [--steps 5] [--methods nerfacto tomato-nerf-fast ...]
    python -m benchmarks.step_speed --data FOLDER ...

The methods' steps are interleaved (A B C A B C ...) so machine noise hits all of them alike; the ratio
of medians is the result. Writes benchmarks/results/step_speed.jsonl (one line per method, appended).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from benchmarks.harness import StepRunner, build_pipeline, machine_info


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--data", type=Path, help="a nerfstudio-data folder")
    source.add_argument("--scene", help="a benchmark scene (configs/benchmarks/scenes.yaml)")
    parser.add_argument("--rays", type=int, default=4096)
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--methods", nargs="+", default=["nerfacto", "tomato-nerf-fast", "tomato-nerf"])
    parser.add_argument("--output", type=Path, default=Path(__file__).parent / "results" / "step_speed.jsonl")
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    if args.scene:
        from benchmarks.scenes import get_scene

        args.data = get_scene(args.scene).path

    runners = {}
    for method in args.methods:
        _, pipeline = build_pipeline(method, args.data, args.rays)
        runners[method] = StepRunner(pipeline)
        runners[method]()  # warm-up step (allocations, first proposal schedule)
    times = {method: [] for method in args.methods}
    for _ in range(args.steps):
        for method, runner in runners.items():
            times[method].append(runner())
    reference = statistics.median(times[args.methods[0]])
    args.output.parent.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y-%m-%dT%H:%M:%S")
    import os

    load = os.getloadavg()[0]  # other processes on the machine slow every method alike (steps interleaved)
    with open(args.output, "a") as out:
        for method in args.methods:
            median = statistics.median(times[method])
            row = {
                "time": stamp,
                "method": method,
                "scene": args.scene or str(args.data),
                "rays_per_batch": args.rays,
                "steps": args.steps,
                "median_step_s": median,
                "rays_per_s": args.rays / median,
                f"speedup_vs_{args.methods[0]}": reference / median,
                "machine": machine_info(),
                "load_average": load,
            }
            out.write(json.dumps(row) + "\n")
            print(f"{method:20s} {median:7.3f} s/step  {args.rays / median:8.0f} rays/s  x{reference / median:5.2f}")


if __name__ == "__main__":
    main()
