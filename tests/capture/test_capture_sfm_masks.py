"""sfm-colour masks: orbit geometry, background pixels far from the plant's points, the Lab k-NN vote, fallback.

The end-to-end check on the rendered orbit (IoU with the true masks) is in test_capture_sfm.py, which
reuses its process-data run.
"""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
from PIL import Image

from tests.capture.capture_synthetic import mask_iou, plant_photo
from tomato_nerf.capture.mask_writing import write_masks
from tomato_nerf.capture.process import SceneOptions
from tomato_nerf.capture.sfm_masks import ColourVote, SfmMaskOptions, far_from_points, orbit_frame, radial_distance, rgb_to_lab


def test_orbit_frame_and_radial_distance_of_a_tilted_circle():
    axis = np.array([0.2, -0.3, 1.0]) / np.linalg.norm([0.2, -0.3, 1.0])
    e1 = np.cross(axis, [1.0, 0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    angles = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    centre = np.array([1.0, 2.0, 3.0])
    centres = centre + 2.5 * (np.outer(np.cos(angles), e1) + np.outer(np.sin(angles), e2))
    centroid, found_axis, radius = orbit_frame(centres)
    assert abs(abs(found_axis @ axis) - 1) < 1e-9 and abs(radius - 2.5) < 1e-9
    points = np.stack([centre + 4.0 * axis, centre + 1.25 * e1 - axis, centre + 5 * e2])
    np.testing.assert_allclose(radial_distance(points, centroid, found_axis, radius), [0.0, 0.5, 2.0], atol=0.05)


class _Camera:
    """A pinhole camera looking down +z (the pycolmap calls far_from_points uses)."""

    def img_from_cam(self, points: np.ndarray) -> np.ndarray:
        return 50.0 * points[:, :2] / points[:, 2:] + np.array([40.0, 30.0])


def test_far_from_points_marks_pixels_away_from_the_projections():
    image = SimpleNamespace(cam_from_world=lambda: SimpleNamespace(matrix=lambda: np.eye(4)[:3]), camera=_Camera())
    points = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])  # the second is behind the camera
    far = far_from_points(image, points, (60, 80), margin=10.0)
    assert not far[30, 40] and not far[30, 49] and far[30, 51] and far[0, 0]
    assert far_from_points(image, points[1:], (60, 80), 10.0).all()  # nothing in front: all far


def test_colour_vote_from_a_few_labelled_pixels_segments_the_photo():
    image, truth = plant_photo(1)
    rng = np.random.default_rng(0)
    rows, cols = rng.integers(0, truth.shape[0], 400), rng.integers(0, truth.shape[1], 400)
    pixels = np.round(image[rows, cols] * 255).astype(np.uint8)
    options = SfmMaskOptions()
    vote = ColourVote.fit(rgb_to_lab(pixels), truth[rows, cols].astype(np.int8), options)
    assert vote is not None
    fraction = vote.plant_fraction(image)
    assert fraction.shape == truth.shape and fraction.min() >= 0 and fraction.max() <= 1
    assert mask_iou(vote.mask(image), truth) > 0.9
    only_background = np.zeros(400, np.int8)
    assert ColourVote.fit(rgb_to_lab(pixels), only_background, options) is None


def test_without_a_model_no_mask_is_written_unless_colour_masks_are_asked_for(tmp_path: Path):
    (tmp_path / "images").mkdir()
    image, truth = plant_photo(2)
    Image.fromarray(np.round(image * 255).astype(np.uint8)).save(tmp_path / "images" / "a.png")
    unchecked = write_masks(tmp_path, ["a.png"], SceneOptions(), None, (256, 192), (256, 192), None)
    assert unchecked.method == "none" and unchecked.coverage is None and "no SfM model" in unchecked.note
    assert not (tmp_path / "masks").exists()
    report = write_masks(tmp_path, ["a.png"], SceneOptions(mask_method="plant"), None, (256, 192), (256, 192), None)
    coverage, method = report.coverage, report.method
    assert method == "plant" and coverage > 0.05 and report.check_row().startswith("not checked")
    written = np.asarray(Image.open(tmp_path / "masks" / "a.png")) > 127
    assert mask_iou(written, truth) > 0.9 and (tmp_path / "masks_preview.png").exists()


def test_orbit_frame_of_a_half_orbit_puts_the_axis_through_the_circle_not_the_arc():
    angles = np.linspace(0, np.pi, 16)  # 180 degrees: the centroid lies 2r/pi off the circle's centre
    centres = np.stack([np.cos(angles), np.sin(angles), np.full(16, 0.5)], axis=1) * [2.0, 2.0, 1.0]
    centre, axis, radius = orbit_frame(centres)
    np.testing.assert_allclose(centre, [0.0, 0.0, 0.5], atol=1e-9)
    assert abs(radius - 2.0) < 1e-9 and abs(abs(axis[2]) - 1) < 1e-9
    line = np.stack([np.linspace(-1, 1, 10), np.zeros(10), 0.01 * np.linspace(-1, 1, 10) ** 2], axis=1)
    centroid, _, _ = orbit_frame(line)  # a straight sweep has no circle: the centroid stays
    np.testing.assert_allclose(centroid, line.mean(axis=0), atol=1e-12)
