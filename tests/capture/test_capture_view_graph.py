"""Look-alike views (tomato_nerf/capture/view_graph.py): the epipolar distance against a plain pixel-space
reference, its extremes, and contradicted pairs found in a real COLMAP database."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from tomato_nerf.capture.view_graph import (
    MAX_EPIPOLAR_PX, contradicted_pairs, drop_pairs, epipolar_distances,
)

FOCAL, SIZE = 200.0, 256


def _rotation(axis, degrees: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.radians(degrees) * np.asarray(axis, float) / np.linalg.norm(axis)).as_matrix()


def _look_at_origin(centre) -> tuple:
    """(R, t) of a world-to-camera pose (OpenCV axes) at ``centre`` looking at the origin, z up."""
    forward = -np.asarray(centre, float) / np.linalg.norm(centre)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rotation = np.stack([right, down, forward])
    return rotation, -rotation @ np.asarray(centre, float)


def _project(points, rotation, translation) -> np.ndarray:
    camera = points @ rotation.T + translation
    return camera[:, :2] / camera[:, 2:]


def _reference_pixels(first_px, second_px, rotation, translation, focal, centre) -> np.ndarray:
    """One match at a time: F = K^-T [t]_x R K^-1 and the mean of the two point-to-line distances in pixels."""
    k = np.array([[focal, 0, centre], [0, focal, centre], [0, 0, 1.0]])
    tx = np.array([[0, -translation[2], translation[1]], [translation[2], 0, -translation[0]], [-translation[1], translation[0], 0]])
    fundamental = np.linalg.inv(k).T @ tx @ rotation @ np.linalg.inv(k)
    out = []
    for (u1, v1), (u2, v2) in zip(first_px, second_px):
        p1, p2 = np.array([u1, v1, 1.0]), np.array([u2, v2, 1.0])
        line2, line1 = fundamental @ p1, fundamental.T @ p2
        out.append(0.5 * (abs(p2 @ line2) / np.hypot(*line2[:2]) + abs(p1 @ line1) / np.hypot(*line1[:2])))
    return np.array(out)


def test_epipolar_distance_matches_the_pixel_space_reference():
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.3, 0.3, (50, 3))
    r1, t1 = _look_at_origin([2.0, 0.0, 0.4])
    r2, t2 = _look_at_origin([1.4, 1.4, 0.5])
    rotation, translation = r2 @ r1.T, t2 - r2 @ r1.T @ t1
    x1, x2 = _project(points, r1, t1), _project(points, r2, t2)
    assert np.max(epipolar_distances(x1, x2, rotation, translation, FOCAL)) < 1e-9

    noisy = x2 + rng.normal(0, 3.0 / FOCAL, x2.shape)  # ~3 px of noise
    got = epipolar_distances(x1, noisy, rotation, translation, FOCAL)
    want = _reference_pixels(x1 * FOCAL + SIZE / 2, noisy * FOCAL + SIZE / 2, rotation, translation, FOCAL, SIZE / 2)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
    assert 0.5 < np.median(got) < 5.0


def test_epipolar_distance_is_finite_without_baseline_and_for_points_on_the_epipole():
    """No baseline: E = 0, every match is consistent (0, not NaN); a point at the epipole has no line (0 / tiny)."""
    x = np.random.default_rng(1).uniform(-0.5, 0.5, (20, 2))
    zero = epipolar_distances(x, x, np.eye(3), np.zeros(3), FOCAL)
    assert np.all(np.isfinite(zero)) and np.all(zero == 0.0)
    at_epipole = epipolar_distances(np.zeros((1, 2)), np.zeros((1, 2)), np.eye(3), np.array([0.0, 0.0, 1.0]), FOCAL)
    assert np.all(np.isfinite(at_epipole))


@dataclass
class _Image:
    name: str
    camera_id: int
    pose: object

    has_pose: bool = True

    def cam_from_world(self):
        return self.pose


class _Model:
    """The part of a pycolmap.Reconstruction that contradicted_pairs reads."""

    def __init__(self, camera, poses: dict):
        self.cameras = {1: camera}
        self.images = {k: _Image(name, 1, pose) for k, (name, pose) in enumerate(poses.items())}


def _database(path: Path, views: dict, pairs: list) -> tuple:
    """A COLMAP database with one pinhole camera, the views' keypoints (pixels) and the pairs' inlier matches."""
    import pycolmap

    camera = pycolmap.Camera.create_from_model_id(1, pycolmap.CameraModelId.SIMPLE_PINHOLE, FOCAL, SIZE, SIZE)
    db = pycolmap.Database.open(path)
    camera_id = db.write_camera(camera)
    ids = {}
    for name, pixels in views.items():
        ids[name] = db.write_image(pycolmap.Image(name=name, camera_id=camera_id))
        db.write_keypoints(ids[name], pixels.astype(np.float32))
    for first, second in pairs:
        geometry = pycolmap.TwoViewGeometry()
        count = len(views[first])
        geometry.inlier_matches = np.c_[np.arange(count), np.arange(count)].astype(np.uint32)
        db.write_two_view_geometry(ids[first], ids[second], geometry)
    db.close()
    return camera, ids


def test_a_pair_matched_as_if_the_views_were_one_is_contradicted_and_can_be_dropped(tmp_path: Path):
    """Four views 90 deg apart around a plant; views a and c (180 deg apart) are 'matched' with the keypoints of the
    same 3D points as seen from a (the look-alike mistake): only that pair is contradicted."""
    import pycolmap

    rng = np.random.default_rng(2)
    points = rng.uniform(-0.3, 0.3, (60, 3))
    centres = {"a.png": [2, 0, 0.4], "b.png": [0, 2, 0.4], "c.png": [-2, 0, 0.4], "d.png": [0, -2, 0.4]}
    poses = {name: _look_at_origin(centre) for name, centre in centres.items()}
    pixels = {name: _project(points, *pose) * FOCAL + SIZE / 2 for name, pose in poses.items()}
    pixels["c.png"] = pixels["a.png"] + rng.normal(0, 0.3, pixels["a.png"].shape)
    pairs = [("a.png", "b.png"), ("a.png", "c.png"), ("a.png", "d.png")]
    camera, ids = _database(tmp_path / "database.db", pixels, pairs)
    model = _Model(camera, {name: pycolmap.Rigid3d(pycolmap.Rotation3d(r), t) for name, (r, t) in poses.items()})

    report = contradicted_pairs(tmp_path / "database.db", model)
    assert report.pairs_checked == 3
    assert report.contradicted == [(ids["a.png"], ids["c.png"])]
    assert report.inlier_share == pytest.approx(1 / 3)
    assert report.lookalike

    drop_pairs(tmp_path / "database.db", report.contradicted)
    again = contradicted_pairs(tmp_path / "database.db", model)
    assert again.pairs_checked == 2 and again.contradicted == [] and not again.lookalike


def test_a_few_wrong_matches_do_not_contradict_a_true_pair(tmp_path: Path):
    import pycolmap

    rng = np.random.default_rng(3)
    points = rng.uniform(-0.3, 0.3, (40, 3))
    poses = {"a.png": _look_at_origin([2, 0, 0.4]), "b.png": _look_at_origin([1.4, 1.4, 0.4])}
    pixels = {name: _project(points, *pose) * FOCAL + SIZE / 2 for name, pose in poses.items()}
    pixels["b.png"][:10] += 5 * MAX_EPIPOLAR_PX  # a quarter of the matches far off
    camera, _ = _database(tmp_path / "database.db", pixels, [("a.png", "b.png")])
    model = _Model(camera, {name: pycolmap.Rigid3d(pycolmap.Rotation3d(r), t) for name, (r, t) in poses.items()})
    report = contradicted_pairs(tmp_path / "database.db", model)
    assert report.pairs_checked == 1 and report.contradicted == [] and not report.lookalike


def test_lookalike_remaps_must_agree_within_half_the_accuracy(monkeypatch, tmp_path: Path):
    """The contradicted pairs are dropped and the rest mapped twice: the same poses -> the 2 px model is kept; poses
    0.7 deg apart on every view (within 1 deg, not within 0.5) -> a problem line, so the next strategy runs."""
    from tests.capture.test_capture_pose_checks import _cameras, _orbit
    from tomato_nerf.capture import sfm_attempts, sfm_steps
    from tomato_nerf.capture.camera_set import CameraSet
    from tomato_nerf.capture.pose_checks import PoseCheck, PoseCheckReport
    from tomato_nerf.capture.sfm_attempts import Attempt, Candidate, SfmInputs
    from tomato_nerf.capture.view_graph import ViewGraphReport

    rng = np.random.default_rng(4)
    names = [f"frame_{k:05d}.png" for k in range(40)]
    true = _orbit()
    tilted = true.copy()
    tilted[:, :3, :3] = _rotation([1, 0, 0], 0.7) @ true[:, :3, :3]  # each camera turned on its own: no similarity undoes it

    class OrbitModel:
        def __init__(self, c2w, strict):
            self.c2w, self.strict = c2w, strict

        def num_reg_images(self) -> int:
            return len(self.c2w)

        def compute_mean_reprojection_error(self) -> float:
            return 0.4

    second = {"c2w": true}
    dropped = []
    monkeypatch.setattr(sfm_attempts, "drop_pairs", lambda database, pairs: dropped.extend(pairs))
    monkeypatch.setattr(sfm_steps, "incremental_map", lambda database, image_dir, work_dir, n, options, strict=False:
                        {0: OrbitModel(second["c2w"] if strict else true, strict)})
    monkeypatch.setattr(sfm_attempts, "check_poses", lambda model, is_video, names: PoseCheckReport(checks=[PoseCheck("common_region", 1.0, 0.9, True, "ok")]))
    monkeypatch.setattr(CameraSet, "from_reconstruction",
                        classmethod(lambda cls, model, names=None: _cameras(model.c2w, rng, order=np.arange(len(model.c2w)))))
    graph = ViewGraphReport(contradicted=[(1, 11), (2, 12)], pairs_checked=200, inlier_share=0.1)
    run = SfmInputs(tmp_path, names, tmp_path, False, sfm_steps.SfmOptions(min_registered_fraction=0.5), tmp_path)
    log = [Attempt("default exhaustive", "40/40 registered")]
    kept = sfm_attempts._remap_without_lookalikes(run, graph, log)
    assert isinstance(kept, Candidate) and kept.reconstruction.strict and kept.report.passed and dropped == [(1, 11), (2, 12)]
    assert "4 px point filter" in log[1].what and "2 px point filter" in log[2].what and kept.attempt == 2  # run order
    assert "agree on 100% of 40 views within 0.5 deg" in log[3].text and not log[3].model

    second["c2w"] = tilted
    problem = sfm_attempts._remap_without_lookalikes(run, graph, log)
    assert isinstance(problem, str) and "look-alike views" in problem and "0% of 40 views within 0.5 deg" in problem
    assert "100% within 1 deg" in log[-1].text
