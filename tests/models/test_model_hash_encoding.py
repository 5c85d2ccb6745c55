"""Our CPU hash grid against a plain per-point reference (nerfacc/gsplat style), and nerfstudio's ranges."""

from __future__ import annotations

import torch

from tomato_nerf.field_components.hash_encoding import CPUHashEncoding, level_resolutions

PRIMES = (1, 2654435761, 805459861)


def reference_encoding(encoding: CPUHashEncoding, point: torch.Tensor) -> torch.Tensor:
    """Trilinear blend of the 8 vertex features at every level, one corner at a time."""
    features = []
    hashed_level = 0
    for level, resolution in enumerate(encoding.resolutions.tolist()):
        n = int(resolution)
        scaled = point * n
        cell = torch.clamp(torch.floor(scaled), 0, n - 1)
        t = scaled - cell
        value = torch.zeros(encoding.features_per_level)
        for c in range(8):
            corner = [(c >> 0) & 1, (c >> 1) & 1, (c >> 2) & 1]
            vertex = [int(cell[k]) + corner[k] for k in range(3)]
            weight = 1.0
            for k in range(3):
                weight *= float(t[k]) if corner[k] else 1.0 - float(t[k])
            if level < encoding.num_dense:
                feature = encoding.dense_grids[level][0, :, vertex[2], vertex[1], vertex[0]]
            else:
                index = (vertex[0] * PRIMES[0]) ^ (vertex[1] * PRIMES[1]) ^ (vertex[2] * PRIMES[2])
                row = index % encoding.hash_table_size + hashed_level * encoding.hash_table_size
                feature = encoding.table[row]
            value = value + weight * feature
        if level >= encoding.num_dense:
            hashed_level += 1
        features.append(value)
    return torch.cat(features)


def test_matches_the_reference_on_dense_and_hashed_levels_including_the_box_faces():
    torch.manual_seed(0)
    encoding = CPUHashEncoding(num_levels=6, min_res=4, max_res=64, log2_hashmap_size=12, features_per_level=2, init_scale=1.0)
    assert 0 < encoding.num_dense < 6  # both kinds of level are exercised
    points = torch.cat([torch.rand(20, 3), torch.tensor([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [1.0, 0.0, 0.5]])])
    ours = encoding(points)
    with torch.no_grad():
        expected = torch.stack([reference_encoding(encoding, p) for p in points])
    assert torch.allclose(ours, expected, atol=1e-5)


def test_gradients_reach_the_table_and_the_positions():
    encoding = CPUHashEncoding(num_levels=4, min_res=4, max_res=128, log2_hashmap_size=10, init_scale=1.0)
    points = torch.rand(50, 3, requires_grad=True)
    encoding(points).square().sum().backward()
    assert torch.isfinite(points.grad).all() and float(points.grad.abs().sum()) > 0
    assert float(encoding.table.grad.abs().sum()) > 0 and float(encoding.dense_grids[0].grad.abs().sum()) > 0


def test_level_resolutions_span_min_to_max_geometrically():
    resolutions = level_resolutions(8, 16, 512)
    assert resolutions[0] == 16 and resolutions[-1] == 512
    ratios = resolutions[1:] / resolutions[:-1]
    assert torch.all(ratios > 1.5) and torch.all(ratios < 1.8)


def test_output_shape_keeps_batch_dimensions():
    encoding = CPUHashEncoding(num_levels=3, min_res=4, max_res=16, log2_hashmap_size=8, features_per_level=4)
    assert encoding(torch.rand(2, 5, 3)).shape == (2, 5, 12)


def test_implementation_is_tcnn_only_with_tiny_cuda_nn_on_cuda(monkeypatch):
    import tomato_nerf.fields.plant_field as plant_field
    from tomato_nerf.field_components.hash_encoding import CPUHashEncoding

    for available, cuda, expected in ((True, True, "tcnn"), (True, False, "torch"), (False, True, "torch"), (False, False, "torch")):
        monkeypatch.setattr(plant_field, "TCNN_AVAILABLE", available)
        assert plant_field.choose_implementation("auto", device_is_cuda=cuda) == expected
    assert plant_field.choose_implementation("torch", device_is_cuda=True) == "torch"  # an explicit choice is kept
    encoding = plant_field.make_hash_encoding("torch", 4, 16, 64, 12, 2)
    assert isinstance(encoding, CPUHashEncoding) and encoding.get_out_dim() == 8
