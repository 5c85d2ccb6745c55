"""process-data's default masks on a greenhouse-like capture: the target, not the floor, walls or look-alike neighbours.

The pose-check tests' 28-view, 224 px orbit (tests/capture/conftest.py: seed 7, supersample 1) before a textured
floor, walls and five neighbours of the same kind, processed once per session by the CLI. Measured: geometry
masks IoU 0.929 mean, 0.887 worst frame against the true target masks with the target's hull (2026-12-18);
before it 0.892 / 0.816; 0.830 / 0.673 with one fit of the colour
vote (its plant samples hold stereo's halo of wall around the leaves), and with it the score moved between 0.83
and 0.88 from run to run while RANSAC's ground plane did; sfm-colour masks of such a capture score 0.18 (they
take the neighbours and the floor).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.capture.conftest import greenhouse_run
from tomato_nerf.metrics.capture_scoring import score_processed_scene

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def greenhouse(greenhouse_folder) -> Path:
    return greenhouse_run("random", greenhouse_folder)[0].path


@pytest.fixture(scope="module")
def processed(greenhouse_folder) -> Path:
    scene, output, result = greenhouse_run("random", greenhouse_folder)
    assert result.returncode == 0, result.stderr[-2000:]
    return output


def test_geometry_masks_find_the_target_among_its_neighbours(greenhouse: Path, processed: Path):
    scored = score_processed_scene(processed, greenhouse)
    print(scored.row())
    assert scored.fraction_ok >= 0.9, scored.row()
    assert scored.mask_method == "geometry"
    assert scored.mask_iou_mean >= 0.85 and scored.mask_iou_min >= 0.75, scored.row()


def test_summary_reports_the_checks_the_choice_and_per_frame_masks(processed: Path):
    record = json.loads((processed / "process_data.json").read_text())
    summary = record["summary"]
    assert summary["pose_checks"]["passed"] is True
    assert {check["name"] for check in summary["pose_checks"]["checks"]} >= {"common_region", "centre_span"}
    assert summary["mask_method"] == "geometry" and summary["mask_note"] == ""  # the first method passed: no fallback
    assert summary["mask_checks"].startswith("passed: the masks hold"), summary["mask_checks"]
    low, high = summary["mask_coverage_range"]
    assert 0.02 < low <= summary["mask_coverage"] <= high < 0.5
    assert 0.0 < summary["mask_consistency_min"] <= summary["mask_consistency"] <= 1.0
    per_frame = record["masks_per_frame"]
    assert len(per_frame) == summary["images_registered"]
    assert all(0.0 <= frame["consistency"] <= 1.0 and frame["coverage"] > 0.0 for frame in per_frame.values())
    assert sum("recall" in frame for frame in per_frame.values()) >= 3  # the SfM keypoint check scored the views
    assert not any(p.name.startswith(".masks_") for p in processed.iterdir())  # no candidate folder left


def test_contact_sheet_shows_frames_from_all_around_the_orbit():
    from tomato_nerf.capture.mask_writing import preview_indices

    azimuths = np.radians(np.array([0, 5, 10, 15, 20, 180, 185, 190, 270, 275, 90, 95, 300, 330, 45, 135]))
    shown = preview_indices(len(azimuths), azimuths, tiles=4)
    assert len(shown) == 4
    spread = np.sort(np.degrees(azimuths[shown]))
    assert np.diff(np.concatenate([spread, spread[:1] + 360])).max() <= 135  # no half of the orbit left out
    assert preview_indices(30, None, tiles=12) == list(range(0, 30, 2))[:12]


def test_a_downward_orbit_gets_checked_geometry_masks(greenhouse_folder):
    """Issue 26's way of filming: looking 30 degrees down at the plant, the textured floor behind it. SIFT's matches
    land on the floor (a few dozen SfM points on the plant), so the target box is the one the views frame and the
    checks pool the views' keypoints; the masks must hold the plant, not floor patches (the bug: IoU 0.03), and
    pass their checks (before the framed box: no masks at all)."""
    scene, output, result = greenhouse_run("random", greenhouse_folder, elevation_deg=30.0)
    assert result.returncode == 0, result.stderr[-2000:]
    scored = score_processed_scene(output, scene.path)
    print(scored.row())
    assert scored.fraction_ok >= 0.9, scored.row()
    assert scored.mask_method == "geometry"
    assert scored.mask_iou_mean >= 0.85 and scored.mask_iou_min >= 0.75, scored.row()
    summary = json.loads((output / "process_data.json").read_text())["summary"]
    assert summary["mask_checks"].startswith("passed"), summary["mask_checks"]


def test_transforms_carry_the_floor_the_cameras_stand_above(greenhouse: Path, processed: Path):
    """process-data writes the ground plane (traits measure the height from it): the cameras' height above it,
    in orbit radii, is the synth capture's own."""
    import numpy as np
    import pycolmap

    truth = json.loads((greenhouse / "scene.json").read_text())
    ground = json.loads((processed / "transforms.json").read_text())["ground_plane"]
    normal, offset = np.asarray(ground["normal"]), ground["offset"]
    assert np.linalg.norm(normal) == pytest.approx(1.0)
    model = pycolmap.Reconstruction(str(processed / "colmap" / "sparse" / "0"))
    centres = np.array([image.projection_center() for image in model.images.values() if image.has_pose])
    heights = centres @ normal + offset
    flat = centres - np.outer(heights, normal)
    radius = np.linalg.norm(flat - flat.mean(axis=0), axis=1).mean()
    assert heights.min() > 0
    assert heights.mean() / radius == pytest.approx(truth["camera_height"] / truth["orbit_radius"], rel=0.03)
