"""Alignment: rigid ICP removes a shift, similarity ICP recovers scale and rotation, garbage fails loudly."""

from __future__ import annotations

import numpy as np
import pytest

from tests.geometry.conftest import plane_grid, rotation_matrix, tomato_like
from tomato_nerf.errors import InputError
from tomato_nerf.geometry.alignment import rotation_angle_deg
from tomato_nerf.geometry.compare import CompareOptions, compare_clouds


def test_icp_removes_a_known_shift(tomato_cloud):
    offset = np.array([0.03, 0.01, -0.02])
    unaligned = compare_clouds(tomato_cloud + offset, tomato_cloud, CompareOptions(sor_neighbors=0))
    aligned = compare_clouds(tomato_cloud + offset, tomato_cloud, CompareOptions(align="icp", sor_neighbors=0))
    assert unaligned.pred_to_ref.mean > 0.005
    assert aligned.pred_to_ref.mean < 1e-6
    assert aligned.alignment.transform[:3, 3] == pytest.approx(-offset, abs=1e-6)
    assert aligned.alignment.scale == pytest.approx(1.0, abs=1e-9)  # rigid: no scale


def test_icp_scale_recovers_scale_and_rotation():
    ref = tomato_like(seed=0)
    sample = tomato_like(seed=1)  # another sampling of the same surfaces
    rotation = rotation_matrix([1.0, 2.0, 3.0], 70.0)
    true_scale = 2.5
    pred = true_scale * sample @ rotation.T + np.array([1.0, -2.0, 3.0])

    baseline = compare_clouds(sample, ref, CompareOptions(sor_neighbors=0)).pred_to_ref.mean
    result = compare_clouds(pred, ref, CompareOptions(align="icp-scale", sor_neighbors=0))
    assert result.alignment.scale == pytest.approx(1.0 / true_scale, rel=0.005)
    assert rotation_angle_deg(result.alignment.rotation @ rotation) < 0.5
    assert result.pred_to_ref.mean < 1.05 * baseline
    assert result.fitness > 0.95


def test_user_scale_then_rigid_icp():
    ref = tomato_like(seed=0)
    pred = 0.5 * ref + 0.1  # a cloud at half size, e.g. a COLMAP reconstruction
    result = compare_clouds(pred, ref, CompareOptions(align="icp", scale=2.0, sor_neighbors=0))
    assert result.pred_to_ref.mean < 1e-6
    assert result.to_dict()["alignment"]["scale_from_file"] == pytest.approx(2.0)
    mapped = pred @ result.total_transform[:3, :3].T + result.total_transform[:3, 3]
    assert np.allclose(mapped, ref, atol=1e-6)


def test_rigid_icp_cannot_fix_a_scale_error():
    ref = tomato_like(4000, seed=0)
    with pytest.raises(InputError, match="could not be aligned"):
        compare_clouds(2.5 * ref, ref, CompareOptions(align="icp", sor_neighbors=0))


@pytest.mark.parametrize("method", ["icp", "icp-scale"])
def test_unrelated_clouds_cannot_be_aligned(method):
    cube = np.random.default_rng(0).uniform(-0.5, 0.5, (8000, 3))  # a solid block vs a thin sheet
    with pytest.raises(InputError, match="could not be aligned"):
        compare_clouds(cube, plane_grid(spacing=0.01), CompareOptions(align=method))
