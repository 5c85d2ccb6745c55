"""Forward + backward time of our CPU hash grid vs nerfstudio's torch HashEncoding, same levels.

    python -m benchmarks.hash_encoding_speed [--points 196608] [--repeats 5]

Interleaved runs, minimum over repeats (the machine is shared); writes benchmarks/results/hash_encoding_speed.json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from nerfstudio.field_components.encodings import HashEncoding

from tomato_nerf.field_components.hash_encoding import CPUHashEncoding

CASES = {
    "proposal (L5, 16..128, T2^14)": (5, 16, 128, 14, 2),
    "proposal all-dense (L5, 16..128, T2^21)": (5, 16, 128, 21, 2),
    "fast field (L8, 16..256, T2^15)": (8, 16, 256, 15, 2),
    "default field (L12, 16..512, T2^17)": (12, 16, 512, 17, 2),
}


def seconds_per_pass(encoding: torch.nn.Module, points: torch.Tensor) -> float:
    start = time.perf_counter()
    encoding(points).square().sum().backward()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--points", type=int, default=196608)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    torch.manual_seed(0)
    points = torch.rand(args.points, 3, requires_grad=True)
    rows = []
    for name, levels in CASES.items():
        ours, theirs = CPUHashEncoding(*levels), HashEncoding(*levels, implementation="torch")
        ours_times, theirs_times = [], []
        for _ in range(args.repeats):
            ours_times.append(seconds_per_pass(ours, points))
            theirs_times.append(seconds_per_pass(theirs, points))
        row = {"case": name, "points": args.points, "ours_s": min(ours_times), "nerfstudio_s": min(theirs_times)}
        row["speedup"] = row["nerfstudio_s"] / row["ours_s"]
        rows.append(row)
        print(f"{name:42s} ours {row['ours_s']:.3f} s  nerfstudio {row['nerfstudio_s']:.3f} s  x{row['speedup']:.2f}")
    out = Path(__file__).parent / "results" / "hash_encoding_speed.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"torch": torch.__version__, "threads": torch.get_num_threads(), "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
