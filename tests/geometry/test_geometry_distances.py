"""Distances and metrics against cases with known answers (no alignment)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.geometry.conftest import plane_grid, tomato_like
from tomato_nerf.geometry.colouring import error_colours
from tomato_nerf.geometry.compare import CompareOptions, compare_clouds
from tomato_nerf.geometry.metrics import DistanceStats, fscore_at

NO_SOR = dict(sor_neighbors=0)


def test_cloud_against_itself_is_zero(tomato_cloud):
    result = compare_clouds(tomato_cloud, tomato_cloud.copy(), CompareOptions())
    for stats in (result.pred_to_ref, result.ref_to_pred):
        assert stats.mean == 0.0 and stats.max == 0.0 and stats.std == 0.0
    assert result.chamfer == 0.0
    assert [s.fscore for s in result.fscores] == [1.0, 1.0, 1.0]
    assert result.fitness == 1.0
    # SOR ran with the paper's 50 neighbours and removed the same few points from both copies.
    assert result.point_counts["pred_after_sor"] == result.point_counts["ref_after_sor"] < len(tomato_cloud)


def test_shift_along_normal_gives_the_offset(plane_cloud):
    offset = 0.01
    interior = plane_cloud[np.all(np.abs(plane_cloud[:, :2]) <= 0.3, axis=1)]
    result = compare_clouds(interior + [0.0, 0.0, offset], plane_cloud, CompareOptions(**NO_SOR))
    assert result.distance_unit == "input units"
    assert result.pred_to_ref.mean == pytest.approx(offset, abs=1e-9)
    assert result.pred_to_ref.max == pytest.approx(offset, abs=1e-9)
    assert result.pred_to_ref.std < 1e-9
    # The reference's border is farther than the offset from the shifted interior patch.
    assert result.ref_to_pred.max > 0.2


def test_units_and_normalized_mode(plane_cloud):
    offset = 0.01
    interior = plane_cloud[np.all(np.abs(plane_cloud[:, :2]) <= 0.3, axis=1)] + [0.0, 0.0, offset]
    metric = compare_clouds(interior, plane_cloud, CompareOptions(units="m", **NO_SOR))
    assert metric.distance_unit == "mm"
    assert metric.pred_to_ref.mean == pytest.approx(10.0, abs=1e-6)
    assert metric.reference_diagonal == pytest.approx(1000.0 * np.sqrt(2.0), rel=1e-9)

    normalized = compare_clouds(interior, plane_cloud, CompareOptions(units="m", normalized=True, **NO_SOR))
    assert "normalized" in normalized.distance_unit
    assert normalized.pred_to_ref.mean == pytest.approx(offset / np.sqrt(2.0), rel=1e-9)
    ref = normalized.ref_points  # reference box: centred at 0, diagonal 1
    assert np.allclose(0.5 * (ref.max(0) + ref.min(0)), 0.0, atol=1e-12)
    assert np.linalg.norm(ref.max(0) - ref.min(0)) == pytest.approx(1.0)
    info = normalized.to_dict()["normalization"]
    assert "diagonal" in info["definition"] and info["diagonal_mm"] == pytest.approx(1000.0 * np.sqrt(2.0))
    assert info["pred_to_ref_mean_mm"] == pytest.approx(10.0)  # back at metric scale


def test_gaussian_noise_matches_half_normal_mean(plane_cloud):
    """Points of a dense plane + isotropic noise N(0, s^2 I): the nearest-neighbour distance is ~|normal
    component|, a half-normal with mean s sqrt(2/pi) and std s sqrt(1 - 2/pi)."""
    s = 0.04  # grid spacing 0.005 = s / 8: the in-plane offset to the nearest grid point adds < 1%
    rng = np.random.default_rng(7)
    pred = np.concatenate([rng.uniform(-0.3, 0.3, (10_000, 2)), np.zeros((10_000, 1))], axis=1)
    pred += rng.normal(scale=s, size=pred.shape)
    result = compare_clouds(pred, plane_cloud, CompareOptions(**NO_SOR))
    assert result.pred_to_ref.mean == pytest.approx(s * np.sqrt(2 / np.pi), rel=0.03)
    assert result.pred_to_ref.std == pytest.approx(s * np.sqrt(1 - 2 / np.pi), rel=0.05)
    assert result.pred_to_ref.median == pytest.approx(s * 0.6745, rel=0.05)  # half-normal median


def test_fscore_is_one_at_large_and_zero_at_tiny_thresholds(tomato_cloud):
    rng = np.random.default_rng(1)
    noisy = tomato_cloud + rng.normal(scale=0.005, size=tomato_cloud.shape)
    large = compare_clouds(noisy, tomato_cloud, CompareOptions(thresholds=(10.0,), **NO_SOR)).fscores[0]
    tiny = compare_clouds(noisy, tomato_cloud, CompareOptions(thresholds=(1e-7,), **NO_SOR)).fscores[0]
    assert (large.precision, large.recall, large.fscore) == (1.0, 1.0, 1.0)
    assert (tiny.precision, tiny.recall, tiny.fscore) == (0.0, 0.0, 0.0)


def test_precision_drops_with_extra_far_points(tomato_cloud):
    far = tomato_cloud[:4000] + [5.0, 0.0, 0.0]  # far from everything in the reference
    result = compare_clouds(np.concatenate([tomato_cloud, far]), tomato_cloud, CompareOptions(**NO_SOR))
    n = len(tomato_cloud)
    for score in result.fscores:
        assert score.precision == pytest.approx(n / (n + 4000))
        assert score.recall == 1.0
        assert score.fscore == pytest.approx(2 * score.precision / (score.precision + 1))
    assert result.chamfer == pytest.approx(0.5 * result.pred_to_ref.mean)
    assert result.pred_to_ref.max > 4.0


def test_thresholds_in_mm():
    ref = plane_grid(spacing=0.01)
    pred = ref + [0.0, 0.0, 0.003]  # 3 mm above, in metres
    result = compare_clouds(pred, ref, CompareOptions(units="m", thresholds_mm=(2.0, 4.0), **NO_SOR))
    assert [s.threshold for s in result.fscores] == pytest.approx([2.0, 4.0])
    assert [s.fscore for s in result.fscores] == [0.0, 1.0]


def test_distance_stats_and_fscore_helpers():
    d = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    stats = DistanceStats.of(d)
    assert (stats.mean, stats.median, stats.max, stats.count) == (2.0, 2.0, 4.0, 5)
    assert stats.std == pytest.approx(np.sqrt(2.0))
    assert stats.scaled(10.0).mean == 20.0 and stats.scaled(10.0).count == 5
    assert fscore_at(d, d, 2.5) == pytest.approx((0.6, 0.6, 0.6))


def test_error_colours_go_from_green_to_red():
    colours = error_colours(np.array([0.0, 0.5, 1.0, 3.0]), vmax=1.0)
    green, _, red, clipped = colours
    assert green[1] > green[0] and green[1] > green[2]  # green dominates at zero error
    assert red[0] > red[1] and red[0] > red[2]  # red dominates at vmax
    assert np.allclose(red, clipped)  # clipped beyond vmax
    assert np.all((colours >= 0) & (colours <= 1))


def test_tomato_like_fixture_is_asymmetric():
    points = tomato_like(3000)
    eigenvalues = np.linalg.eigvalsh(np.cov(points.T))
    assert np.min(np.diff(eigenvalues)) / eigenvalues.max() > 0.05  # distinct principal axes for PCA starts
