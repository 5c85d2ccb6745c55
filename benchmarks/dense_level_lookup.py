"""Dense hash-grid levels: ``grid_sample`` (what CPUHashEncoding uses) vs the hashed levels' one-gather path.

    python -m benchmarks.dense_level_lookup [--points 65536] [--repeats 3] [--threads 1]

Same features (checked), forward + backward, interleaved, minimum over repeats; tomato-nerf-fast's field
levels (L8, 16..128, T2^18: 5 dense levels). Writes benchmarks/results/dense_level_lookup.json.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from torch import Tensor

from benchmarks.hash_encoding_speed import seconds_per_pass
from tomato_nerf.field_components.hash_encoding import CPUHashEncoding


class GatheredDenseLevels(torch.nn.Module):
    """The dense levels of ``encoding`` as one flat table, read like the hashed levels: 1:1 vertex index
    i = x + (n+1) y + (n+1)^2 z, one index_select for all levels and corners, blended by one bmm."""

    def __init__(self, encoding: CPUHashEncoding) -> None:
        super().__init__()
        grids = list(encoding.dense_grids)
        self.features = encoding.features_per_level
        self.table = torch.nn.Parameter(torch.cat([g.detach().permute(0, 2, 3, 4, 1).reshape(-1, self.features) for g in grids]))
        sides = torch.tensor([g.shape[-1] for g in grids])
        self.register_buffer("resolutions", (sides - 1).float())
        self.register_buffer("sides", sides)
        self.register_buffer("offsets", torch.cat([torch.zeros(1, dtype=torch.long), (sides**3).cumsum(0)[:-1]]))

    def forward(self, positions: Tensor) -> Tensor:
        scaled = positions[:, None, :] * self.resolutions[None, :, None]
        cell = torch.minimum(torch.floor(scaled).clamp_min(0), (self.resolutions - 1)[None, :, None])
        frac = scaled - cell
        vertices = torch.stack([cell.long(), cell.long() + 1], dim=-1)  # [n, L, 3, 2]
        weights1d = torch.stack([1 - frac, frac], dim=-1)
        weights = (weights1d[:, :, 2, :, None, None] * weights1d[:, :, 1, None, :, None] * weights1d[:, :, 0, None, None, :])
        side = self.sides[None, :, None, None, None]
        index = vertices[:, :, 2, :, None, None] * side * side + vertices[:, :, 1, None, :, None] * side + vertices[:, :, 0, None, None, :]
        index = index.reshape(len(positions), -1, 8) + self.offsets[None, :, None]
        corners = self.table.index_select(0, index.reshape(-1)).view(-1, 8, self.features)
        return torch.bmm(weights.reshape(-1, 1, 8), corners).view(len(positions), -1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--points", type=int, default=65536)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    encoding = CPUHashEncoding(num_levels=8, min_res=16, max_res=128, log2_hashmap_size=18)
    gathered = GatheredDenseLevels(encoding)
    points = torch.rand(args.points, 3)

    def dense_by_grid_sample(positions: Tensor) -> Tensor:
        return torch.cat(encoding.dense_features(positions), dim=-1)

    with torch.no_grad():
        difference = float((dense_by_grid_sample(points) - gathered(points)).abs().max())
    grid_times, gather_times = [], []
    for _ in range(args.repeats):
        grid_times.append(seconds_per_pass(dense_by_grid_sample, points))
        gather_times.append(seconds_per_pass(gathered, points))
    row = {
        "points": args.points, "dense_levels": encoding.num_dense, "threads": args.threads, "max_feature_difference": difference,
        "grid_sample_s": min(grid_times), "gather_s": min(gather_times), "torch": torch.__version__,
    }
    print(f"{encoding.num_dense} dense levels, {args.points} points: grid_sample {row['grid_sample_s']:.3f} s, "
          f"gather {row['gather_s']:.3f} s (x{row['gather_s'] / row['grid_sample_s']:.2f}); max |difference| {difference:.1e}")
    out = Path(__file__).parent / "results" / "dense_level_lookup.json"
    out.write_text(json.dumps(row, indent=1))


if __name__ == "__main__":
    main()
