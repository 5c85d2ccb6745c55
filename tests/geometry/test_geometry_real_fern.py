"""On a real, irregular cloud: the COLMAP sparse model of LLFF fern (10k points, hand-held iPhone capture)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.geometry.conftest import rotation_matrix
from tomato_nerf.errors import InputError
from tomato_nerf.geometry.alignment import rotation_angle_deg
from tomato_nerf.geometry.compare import CompareOptions, compare_clouds
from tomato_nerf.geometry.compare_files import compare_files
from tomato_nerf.geometry.io import read_points

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
FERN_POINTS = DATA / "fern" / "sparse" / "0" / "points3D.bin"


@pytest.fixture(scope="module")
def fern_points() -> np.ndarray:
    if not FERN_POINTS.exists():
        pytest.skip(f"real data not found at {FERN_POINTS} (../shared/data is absent on this machine)")
    return read_points(FERN_POINTS)


def test_reads_colmap_points3d_bin(fern_points):
    assert fern_points.shape == (10091, 3)
    assert np.isfinite(fern_points).all() and np.ptp(fern_points, axis=0).min() > 1.0


def test_fern_against_itself_via_files(fern_points, tmp_path):
    """The written error cloud is the compared prediction: the points kept after SOR, in the reference's frame
    (each on a fern point), each with its distance (0 here) -- not just a file (catches a cloud written before
    the filter or the alignment, or with another cloud's distances)."""
    from scipy.spatial import cKDTree

    from tomato_nerf.point_cloud_io import read_ply

    result = compare_files(FERN_POINTS, FERN_POINTS, tmp_path / "out", CompareOptions())
    assert result.pred_to_ref.max == 0.0 and result.chamfer == 0.0
    assert 0 < result.point_counts["ref_input"] - result.point_counts["ref_after_sor"] < 0.1 * len(fern_points)
    written = read_ply(tmp_path / "out" / "error_cloud.ply")
    assert len(written.points) == result.point_counts["pred_after_sor"] and written.colors is not None
    offsets, _ = cKDTree(fern_points).query(written.points)
    assert offsets.max() < 1e-6 * np.ptp(fern_points, axis=0).max(), offsets.max()
    np.testing.assert_array_equal(written.attributes["scalar_C2C_distance"], 0.0)


def test_icp_scale_recovers_a_similarity_of_a_subset(fern_points):
    """A random 60% of the points, scaled by 0.27 (as an arbitrary-scale reconstruction), rotated, moved."""
    rng = np.random.default_rng(4)
    subset = fern_points[rng.random(len(fern_points)) < 0.6]
    rotation = rotation_matrix([0.3, -1.0, 0.5], 40.0)
    pred = 0.27 * subset @ rotation.T + np.array([5.0, 1.0, -2.0])
    result = compare_clouds(pred, fern_points, CompareOptions(align="icp-scale"))
    assert result.alignment.scale == pytest.approx(1 / 0.27, rel=0.01)
    assert rotation_angle_deg(result.alignment.rotation @ rotation) < 1.0
    assert result.pred_to_ref.median < 1e-3 * result.reference_diagonal


def test_truncated_colmap_file_is_an_input_error(fern_points, tmp_path):
    path = tmp_path / "points3D.bin"
    path.write_bytes(FERN_POINTS.read_bytes()[:5000])
    with pytest.raises(InputError, match="COLMAP"):
        read_points(path)
