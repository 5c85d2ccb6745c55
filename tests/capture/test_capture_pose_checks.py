"""Pose sanity checks (tomato_nerf.capture.pose_checks) on constructed camera sets: real captures pass,
the impossible ones SfM produces on repetitive texture fail, with the check that names the problem."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tomato_nerf.capture.camera_set import CameraSet
from tomato_nerf.capture.pose_checks import check_poses, span_ratio, view_turn_deg
from tomato_nerf.synth.cameras import look_at

RES, FOCAL = 256, 274.0  # 50 deg field of view


def _plant_points(rng: np.random.Generator, count: int = 400, size: float = 0.3):
    """A plant-sized cloud at the origin and its track lengths (3-8 views)."""
    return rng.normal(0, size / 2, (count, 3)), rng.integers(3, 9, count)


def _cameras(c2w: np.ndarray, rng: np.random.Generator, points=True, order=None) -> CameraSet:
    xyz, tracks = _plant_points(rng) if points else (None, None)
    return CameraSet.from_c2w(c2w, "opengl", RES, RES, FOCAL, FOCAL, xyz, tracks, order)


def _orbit(views: int = 40, radius: float = 1.0, height: float = 0.2, target=(0, 0, 0)) -> np.ndarray:
    azimuth = 2 * np.pi * np.arange(views) / views
    return np.stack([look_at(np.array([radius * np.cos(a), radius * np.sin(a), height]), np.asarray(target, float)) for a in azimuth])


def _rotate(c2w: np.ndarray, axis: np.ndarray, degrees: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    rotation = Rotation.from_rotvec(np.radians(degrees) * np.asarray(axis, float)).as_matrix()
    out = c2w.copy()
    out[..., :3, :3] = rotation @ c2w[..., :3, :3]
    out[..., :3, 3] = c2w[..., :3, 3] @ rotation.T
    return out


def _failed(report) -> list:
    return [check.name for check in report.checks if not check.passed]


def test_circle_orbit_passes_as_images_and_video():
    rng = np.random.default_rng(0)
    for is_video in (False, True):
        report = check_poses(_cameras(_orbit(), rng), is_video=is_video)
        assert report.passed, report.rows()
        assert np.linalg.norm(report.focus) < 0.01
    names = [check.name for check in report.checks]
    assert names == ["common_region", "centre_span", "smooth_motion", "central_points"]


def test_tilted_hand_held_orbit_passes():
    """Orbit plane tilted 25 deg, height and radius jitter, aim off the plant by up to 10 % of the radius, roll."""
    rng = np.random.default_rng(1)
    views = 36
    c2w = []
    for k, a in enumerate(2 * np.pi * np.arange(views) / views + rng.normal(0, 0.03, views)):
        radius = 1.0 + rng.normal(0, 0.05)
        position = np.array([radius * np.cos(a), radius * np.sin(a), 0.3 + rng.normal(0, 0.05)])
        pose = look_at(position, rng.normal(0, 0.05, 3))
        pose[:3, :3] = pose[:3, :3] @ _rotate(np.eye(4), [0, 0, 1], rng.normal(0, 5))[:3, :3]  # roll about the axis
        c2w.append(pose)
    c2w = _rotate(np.stack(c2w), [1, 0, 0], 25.0)
    report = check_poses(_cameras(c2w, rng), is_video=True)
    assert report.passed, report.rows()
    assert np.linalg.norm(report.focus) < 0.1


def test_linear_sweep_looking_at_the_plant_passes():
    """A dolly 2 m along a row, 1.2 m from the plant, always aimed at it (turn 80 deg, centres collinear)."""
    rng = np.random.default_rng(2)
    c2w = np.stack([look_at(np.array([x, -1.2, 0.3]), np.zeros(3)) for x in np.linspace(-1, 1, 30)])
    cameras = _cameras(c2w, rng)
    assert span_ratio(cameras.centres) < 1e-6 and 70 < view_turn_deg(cameras.rotations) < 90
    report = check_poses(cameras, is_video=True)
    assert report.passed, report.rows()


def test_forward_facing_capture_passes():
    """LLFF-like: a 4 x 5 grid of parallel cameras 0.3 m wide, the scene 2 m ahead (nearly parallel axes)."""
    rng = np.random.default_rng(3)
    c2w = np.stack([look_at(np.array([x, -2.0, z]), np.array([x, 0.0, z])) for x in np.linspace(-0.15, 0.15, 5) for z in np.linspace(-0.1, 0.1, 4)])
    points, tracks = _plant_points(rng)
    cameras = CameraSet.from_c2w(c2w, "opengl", RES, RES, FOCAL, FOCAL, points, tracks)
    report = check_poses(cameras, is_video=False)
    assert report.passed, report.rows()
    assert abs(report.focus[1]) < 0.5  # the prior put p at the points' depth


def test_collinear_centres_with_orbit_rotations_fail():
    """The issue-13 failure: the orbit's rotations (turn 180 deg), centres squeezed onto a line."""
    rng = np.random.default_rng(4)
    c2w = _orbit()
    c2w[:, :3, 3] = np.linspace(-1, 1, len(c2w))[:, None] * np.array([1.0, 0.2, 0.0]) + rng.normal(0, 0.01, (len(c2w), 3))
    report = check_poses(_cameras(c2w, rng), is_video=False)
    assert {"common_region", "centre_span"} <= set(_failed(report)), report.rows()
    assert report.first_failure.name == "common_region"
    span = next(check for check in report.checks if check.name == "centre_span")
    assert span.message.startswith("camera centres collinear") and span.value < 0.1


def test_video_with_one_jump_fails():
    """One frame registered 30 % of the radius off the path (and its rotation 20 deg off)."""
    rng = np.random.default_rng(5)
    c2w = _orbit(60)
    c2w[31] = _rotate(c2w[31:32], [0, 0, 1], 20.0)[0]
    c2w[31, :3, 3] += np.array([0.3, 0.0, 0.0])
    report = check_poses(_cameras(c2w, rng), is_video=True)
    assert _failed(report) == ["smooth_motion"], report.rows()
    assert "jumps at frame 31" in report.first_failure.message
    assert _failed(check_poses(_cameras(c2w, rng), is_video=False)) == ["smooth_motion"]  # photos in path order
    shuffled = rng.permutation(len(c2w))
    report = check_poses(_cameras(c2w[shuffled], rng), is_video=False)  # no order to check
    assert report.passed and "smooth_motion" not in [check.name for check in report.checks]


def test_video_with_missing_frames_and_varying_speed_passes():
    """Frames 20-24 without a pose (the gap is in ``order``), the user walking 2x faster for a while."""
    rng = np.random.default_rng(6)
    azimuth = np.cumsum(np.where(np.arange(80) % 20 < 10, 1.0, 2.0))
    azimuth = 2 * np.pi * azimuth / azimuth[-1] * 0.98
    order = np.array([k for k in range(80) if not 20 <= k < 25])
    c2w = np.stack([look_at(np.array([np.cos(a), np.sin(a), 0.2]), np.zeros(3)) for a in azimuth[order]])
    report = check_poses(_cameras(c2w, rng, order=order), is_video=True)
    assert report.passed, report.rows()


def test_video_folding_back_fails():
    """The path zig-zags: every other frame steps back (a mirrored, interleaved solution)."""
    rng = np.random.default_rng(7)
    azimuth = 2 * np.pi * np.arange(40) / 40
    azimuth[1::2] -= 2 * (2 * np.pi / 40)
    c2w = np.stack([look_at(np.array([np.cos(a), np.sin(a), 0.2]), np.zeros(3)) for a in azimuth])
    report = check_poses(_cameras(c2w, rng), is_video=True)
    assert "smooth_motion" in _failed(report), report.rows()


def test_cameras_looking_outward_fail():
    rng = np.random.default_rng(8)
    c2w = _orbit()
    c2w[:, :3, 0] *= -1  # turn each camera 180 deg about its up axis: it looks away from the plant
    c2w[:, :3, 2] *= -1
    report = check_poses(_cameras(c2w, rng), is_video=False)
    assert report.first_failure.name == "common_region", report.rows()
    assert report.first_failure.value < 0.1


def test_no_shared_points_near_the_focus_fail():
    rng = np.random.default_rng(9)
    cameras = _cameras(_orbit(), rng)
    cameras.points = cameras.points + np.array([5.0, 0.0, 0.0])  # all structure far outside the orbit
    assert _failed(check_poses(cameras, is_video=False)) == ["central_points"]


def test_report_rows_and_record():
    rng = np.random.default_rng(10)
    report = check_poses(_cameras(_orbit()[rng.permutation(40)], rng), is_video=False)
    rows = report.rows()
    assert [name for name, _ in rows] == ["pose check: common_region", "pose check: centre_span", "pose check: central_points"]
    assert all(text.startswith("ok: ") for _, text in rows)
    record = json.loads(json.dumps(report.record()))
    assert record["passed"] is True and len(record["checks"]) == 3
    assert record["checks"][0]["value"] == pytest.approx(1.0)
    assert check_poses(_cameras(_orbit(2), rng), is_video=True).checks == []


def test_steep_orbit_passes_and_its_centres_on_a_line_fail_the_span():
    """At 45 deg elevation the axes differ by at most 90 deg, the cameras' rotations still by 180 deg."""
    rng = np.random.default_rng(11)
    c2w = _orbit(height=1.0)
    assert check_poses(_cameras(c2w, rng), is_video=True).passed
    assert view_turn_deg(c2w[:, :3, :3]) == pytest.approx(180.0, abs=0.5)
    c2w[:, :3, 3] = np.linspace(-1, 1, len(c2w))[:, None] * np.array([1.0, 0.0, 0.0])
    span = next(check for check in check_poses(_cameras(c2w, rng), is_video=False).checks if check.name == "centre_span")
    assert not span.passed and span.message.startswith("camera centres collinear")


def test_photo_set_breaking_off_passes_but_a_video_does_not():
    """Photos in file order: an orbit, then three close-ups from elsewhere (a break, not a spike) is a capture;
    the same poses as a video are a jump."""
    rng = np.random.default_rng(12)
    c2w = np.concatenate([_orbit(36), np.stack([look_at(np.array([0.3, 0.3 + 0.1 * k, 0.5]), np.zeros(3)) for k in range(3)])])
    report = check_poses(_cameras(c2w, rng), is_video=False)
    assert report.passed and report.off_path == [36, 37, 38]  # the close-ups are left out, the orbit kept
    assert _failed(check_poses(_cameras(c2w, rng), is_video=True)) == ["smooth_motion"]


def test_photos_registered_onto_a_look_alike_at_the_ends_are_left_out():
    """Measured on the benchmark's regular-texture seed 101 (8 copies of the target every 45 deg): photos 0 and 37-39
    of an orbit in 9 deg steps were registered 90 deg further round; every check passed. Their breaks lie within the
    ends a photo path may break off in, so the model passes, without them."""
    rng = np.random.default_rng(14)
    azimuth = np.radians(9.0 * np.arange(40) + np.where((np.arange(40) == 0) | (np.arange(40) >= 37), 90.0, 0.0))
    c2w = np.stack([look_at(np.array([np.cos(a), np.sin(a), 0.2]), np.zeros(3)) for a in azimuth])
    report = check_poses(_cameras(c2w, rng), is_video=False)
    assert report.passed and report.off_path == [0, 37, 38, 39], report.rows()
    assert "4 photos at the ends break off the path (frames 0, 37, 38, 39)" in report.checks[2].message
    assert check_poses(_cameras(_orbit(), rng), is_video=False).off_path == []  # an unbroken orbit keeps every photo


def test_off_path_photos_are_deregistered_and_too_few_left_is_one_error(tmp_path):
    """run_sfm's last step: the photos the checks leave out lose their pose (the summary's kept model says so); when
    fewer than the registered share needed are left, one InputError line."""
    from tomato_nerf.capture import sfm_attempts
    from tomato_nerf.capture.pose_checks import PoseCheck, PoseCheckReport
    from tomato_nerf.errors import InputError

    class Image:
        def __init__(self, name, frame_id):
            self.name, self.frame_id, self.has_pose = name, frame_id, True

    class Model:
        def __init__(self, count):
            self.images = {k: Image(f"frame_{k:05d}.png", 100 + k) for k in range(count)}

        def deregister_frame(self, frame_id):
            self.images[frame_id - 100].has_pose = False

        def num_reg_images(self):
            return sum(image.has_pose for image in self.images.values())

    names = [f"frame_{k:05d}.png" for k in range(40)]
    report = PoseCheckReport(checks=[PoseCheck("smooth_motion", 0.0, 0.15, True, "", off_path=[0, 37, 38, 39])])
    run = sfm_attempts.SfmInputs(tmp_path, names, tmp_path, False, sfm_attempts.SfmOptions(min_registered_fraction=0.8), tmp_path)
    model = Model(40)
    log = [sfm_attempts.Attempt("default exhaustive", "40/40 registered"), sfm_attempts.Attempt("repeat", "100% agree", model=False)]
    sfm_attempts._leave_out_off_path(run, sfm_attempts.Candidate(model, report, 0), log)
    assert model.num_reg_images() == 36 and not model.images[0].has_pose and model.images[1].has_pose
    assert log[0].what == "default exhaustive" and "left out 4 photos" in log[0].notes[0] and "36/40" in log[0].notes[0]
    assert "left out 4 photos" in log[0].line() and log[1].notes == ()  # noted on the chosen model's attempt
    strict = sfm_attempts.SfmInputs(tmp_path, names, tmp_path, False, sfm_attempts.SfmOptions(min_registered_fraction=0.91), tmp_path)
    with pytest.raises(InputError, match="leaving 36 of 40 .37 needed"):
        sfm_attempts._leave_out_off_path(strict, sfm_attempts.Candidate(Model(40), report, 0), log)


def test_photo_set_folded_onto_itself_fails():
    """Measured on a regular-texture orbit: SfM put views 0-7, 8-27 and 28-39 on three overlapping arcs (the
    scene's 4-fold symmetry); every camera still aims at the plant and the centres span a circle."""
    rng = np.random.default_rng(13)
    azimuth = np.radians(np.concatenate([-172 + 7 * np.arange(8), -52 + 10.5 * np.arange(20), 29 + 13.7 * np.arange(12)]))
    c2w = np.stack([look_at(np.array([np.cos(a), np.sin(a), 0.2]), np.zeros(3)) for a in azimuth])
    report = check_poses(_cameras(c2w, rng), is_video=False)
    assert _failed(report) == ["smooth_motion"], report.rows()
    assert "jumps at frame 28" in report.first_failure.message  # the larger of its two breaks


def _hand_held_walk(azimuth_deg: np.ndarray, height: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Photos on a hand-held walk round the plant: radius, height and aim jitter, roll about the axis."""
    c2w = []
    for a, h in zip(np.radians(azimuth_deg) + rng.normal(0, 0.03, len(azimuth_deg)), height):
        radius = 1.0 + rng.normal(0, 0.05)
        pose = look_at(np.array([radius * np.cos(a), radius * np.sin(a), h + rng.normal(0, 0.03)]), rng.normal(0, 0.05, 3))
        pose[:3, :3] = pose[:3, :3] @ _rotate(np.eye(4), [0, 0, 1], rng.normal(0, 5))[:3, :3]
        c2w.append(pose)
    return np.stack(c2w)


def test_photo_walk_with_a_gap_passes():
    """A walk of 40 photos 9 deg apart whose photos 15-20 were deleted (the rest named 0-33 in file order, so
    ``order`` has no gap) and the user crouched meanwhile: one step of 63 deg in the middle that goes on round the
    plant. The model passes and keeps every photo; so does the walk with the gap in ``order``."""
    for seed in range(5):
        rng = np.random.default_rng(seed)
        kept = np.array([k for k in range(40) if not 15 <= k < 21])
        c2w = _hand_held_walk(9.0 * kept, np.where(kept < 15, 0.2, 0.35), rng)
        report = check_poses(_cameras(c2w, rng), is_video=False)
        assert report.passed and report.off_path == [], report.rows()
        assert "1 gap in the walk (a long step on round the common point after frame 14)" in report.checks[2].message
        assert check_poses(_cameras(c2w, rng, order=kept), is_video=False).passed


def test_a_long_step_onto_ground_the_walk_covers_is_not_a_gap():
    """Photos 20-39 of a 40-photo orbit registered 90 deg further round (a look-alike): the long step at photo 20
    goes on forward and turns as it moves, but photos 30-39 land on photos 0-9 (the walk covers a stretch twice)."""
    rng = np.random.default_rng(15)
    azimuth = 9.0 * np.arange(40) + np.where(np.arange(40) >= 20, 90.0, 0.0)
    report = check_poses(_cameras(_hand_held_walk(azimuth, np.full(40, 0.2), rng), rng), is_video=False)
    assert _failed(report) == ["smooth_motion"], report.rows()
    assert "jumps at frame" in report.first_failure.message and "gap" not in report.first_failure.message


def test_a_view_registered_back_along_the_walk_is_a_spike_not_a_gap():
    """Photo 20 of an orbit registered two photos back and 0.1 higher, still aimed at the plant: the step after it is
    long and goes on forward, but photos 19 and 21 continue the walk without it."""
    rng = np.random.default_rng(17)
    azimuth, height = 9.0 * np.arange(40), np.full(40, 0.2)
    azimuth[20], height[20] = 9.0 * 18, 0.3
    c2w = np.stack([look_at(np.array([np.cos(a), np.sin(a), h]), np.zeros(3)) for a, h in zip(np.radians(azimuth), height)])
    report = check_poses(_cameras(c2w, rng), is_video=False)
    assert _failed(report) == ["smooth_motion"] and "jumps at frame 20" in report.first_failure.message, report.rows()


def test_a_long_step_back_or_without_turning_is_not_a_gap():
    """Photos 20-39 registered 60 deg back round the plant and 0.3 higher (a fold that lands beside the photos it
    repeats): the long step goes backwards. A sweep along a row whose photos after a long step turn by one step only
    (placed 6 steps on, aimed as 1 step on): the views do not turn as the step sweeps round the plant."""
    rng = np.random.default_rng(16)
    back = np.arange(40) >= 20
    c2w = _hand_held_walk(9.0 * np.arange(40) - np.where(back, 60.0, 0.0), np.where(back, 0.5, 0.2), rng)
    report = check_poses(_cameras(c2w, rng), is_video=False)
    assert _failed(report) == ["smooth_motion"], report.rows()

    x = np.linspace(-1, 1, 36)
    kept = np.array([k for k in range(36) if not 15 <= k < 20])
    c2w = np.stack([look_at(np.array([x[k], -1.2, 0.3]), np.zeros(3)) for k in kept])
    assert check_poses(_cameras(c2w, rng), is_video=False).passed  # the gap as it is
    aims = np.stack([look_at(np.array([x[k], -1.2, 0.3]), np.zeros(3)) for k in np.where(kept < 15, kept, kept - 5)])
    c2w[:, :3, :3] = aims[:, :3, :3]
    report = check_poses(_cameras(c2w, rng), is_video=False)
    assert _failed(report) == ["smooth_motion"] and "jumps at frame 14" in report.first_failure.message, report.rows()


# -- real SfM on small greenhouse captures ------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("texture", ["random", "regular"])
def test_greenhouse_capture_gets_right_poses_or_one_error_line(texture: str, greenhouse_folder):
    """process-data as a user runs it on a 28-view, 224 px orbit before a near floor, walls and neighbours
    (tests/capture/conftest.py): exit 0 with >= 90 % of the views within 1 deg / 1 % of the orbit radius, or exit 2
    with one line on stderr. Measured: random texture exits 0 (28/28 ok, median 0.5 deg, 0.3 %); the regular
    texture registers 5-9 of 28 views in all three attempts and exits 2."""
    from tests.capture.conftest import greenhouse_run
    from tomato_nerf.metrics.capture_scoring import score_processed_scene

    greenhouse, output, result = greenhouse_run(texture, greenhouse_folder)
    if result.returncode == 0:
        scored = score_processed_scene(output, greenhouse.path)
        print(greenhouse.path.name, scored.row())
        assert scored.fraction_ok >= 0.9, scored.row()
        assert "SfM attempt" in result.stdout
        lines = json.loads((output / "process_data.json").read_text())["summary"]["sfm_attempts"]
        assert sum(line.endswith(" (kept)") for line in lines) == 1, lines  # one line per attempt, the kept one marked
    else:
        assert result.returncode == 2, result.stderr[-2000:]
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr[-2000:]
        assert not output.exists()
        print(greenhouse.path.name, lines[0])
    if texture == "random":
        assert result.returncode == 0, result.stderr[-2000:]  # a good capture must not be refused


def test_strict_remap_tries_another_mapper_seed_before_keeping_the_first_model(monkeypatch, tmp_path):
    """The 2 px re-map of a near-background capture: a model that fails its checks with mapper seed 0 is followed
    by a try with seed 1, whose passing model is kept; with one try the first model stays. The log is in run order."""
    from tomato_nerf.capture import sfm_attempts, sfm_steps
    from tomato_nerf.capture.pose_checks import PoseCheck, PoseCheckReport
    from tomato_nerf.capture.sfm_attempts import Attempt, Candidate, SfmInputs

    class FakeModel:
        def __init__(self, seed: int):
            self.seed = seed

        def num_reg_images(self) -> int:
            return 40

        def compute_mean_reprojection_error(self) -> float:
            return 0.4

    seeds_mapped = []

    def fake_map(database, image_dir, work_dir, num_images, options, strict=False):
        assert strict
        seeds_mapped.append(options.seed)
        return {0: FakeModel(options.seed)}

    def fake_checks(model, is_video, names):
        passed = getattr(model, "seed", None) != 0  # seed 0's re-map has a jump in its camera path
        return PoseCheckReport(checks=[PoseCheck("smooth_motion", 0.0 if passed else 1.0, 0.15, passed, "a jump at frame 4")])

    monkeypatch.setattr(sfm_steps, "incremental_map", fake_map)
    monkeypatch.setattr(sfm_attempts, "check_poses", fake_checks)
    names = [f"frame_{k:05d}.png" for k in range(40)]
    run = SfmInputs(tmp_path, names, tmp_path, False, sfm_steps.SfmOptions(), tmp_path)
    best = Candidate(FakeModel(-1), PoseCheckReport(), 0)  # the 4 px model that passed its checks
    log = [Attempt("default exhaustive", "40/40 registered")]
    kept = sfm_attempts._refine_near_background(run, best, log)
    assert seeds_mapped == [0, 1] and kept.reconstruction.seed == 1 and kept.report.passed
    assert [attempt.what.split("(")[-1] for attempt in log] == ["default exhaustive", "mapper seed 0)", "mapper seed 1)"]
    assert kept.attempt == 2 and not any(attempt.kept for attempt in log)  # run_sfm marks the kept one
    assert "a jump at frame 4" in log[1].outcome and log[2].outcome.endswith("all pose checks passed")

    seeds_mapped.clear()
    repeat_checked = []
    monkeypatch.setattr(sfm_attempts, "_check_repeatable", lambda run, model, *args: repeat_checked.append(model))
    log = [Attempt("default exhaustive", "40/40 registered")]
    kept = sfm_attempts._refine_near_background(SfmInputs(tmp_path, names, tmp_path, False, sfm_steps.SfmOptions(strict_remap_tries=1), tmp_path), best, log)
    assert seeds_mapped == [0] and kept is best and len(log) == 2 and "mapper seed 0" in log[1].what
    assert repeat_checked == [best.reconstruction]  # the first model is kept only once it proved repeatable


def _drifted(c2w: np.ndarray, degrees: float, views: slice) -> np.ndarray:
    """``c2w`` with the views of ``views`` turned by ``degrees`` about their own vertical axis, moved 2 % out."""
    out = c2w.copy()
    turned = _rotate(c2w[views], np.array([0.0, 0.0, 1.0]), degrees)
    out[views, :3, :3] = turned[:, :3, :3]
    out[views, :3, 3] *= 1.02
    return out


def test_pose_agreement_ignores_a_similarity_and_counts_drifted_views():
    from tomato_nerf.capture.camera_set import pose_agreement

    rng = np.random.default_rng(0)
    c2w = _orbit()
    moved = _rotate(c2w, np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8]), 37.0)
    moved[:, :3, 3] = 2.5 * moved[:, :3, 3] + np.array([4.0, -1.0, 0.5])  # another SfM frame: scale, offset
    order = np.arange(40)
    share, views = pose_agreement(_cameras(moved, rng, order=order), _cameras(c2w, rng, order=order))
    assert share == 1.0 and views == 40
    share, _ = pose_agreement(_cameras(_drifted(c2w, 3.0, slice(0, 12)), rng, order=order), _cameras(c2w, rng, order=order))
    assert 0.6 <= share <= 0.75  # 12 of 40 drifted (and the alignment spreads a little of it)
    # views registered by one model only do not count
    share, views = pose_agreement(_cameras(c2w[:30], rng, order=order[:30]), _cameras(c2w[10:], rng, order=order[10:]))
    assert share == 1.0 and views == 20


def test_a_kept_first_model_must_be_repeatable(monkeypatch, tmp_path):
    """Mapped again with another seed: the same poses -> kept, the check logged; poses that drift on a third of the
    views -> one InputError line saying the poses are not repeatable."""
    from tomato_nerf.capture import sfm_attempts, sfm_steps
    from tomato_nerf.capture.sfm_attempts import Attempt, SfmInputs
    from tomato_nerf.errors import InputError

    rng = np.random.default_rng(1)
    names = [f"frame_{k:05d}.png" for k in range(40)]
    true = _orbit()

    class OrbitModel:
        def __init__(self, c2w):
            self.c2w = c2w

        def num_reg_images(self) -> int:
            return len(self.c2w)

    again = {"model": OrbitModel(true)}
    monkeypatch.setattr(sfm_steps, "incremental_map", lambda *args, **kwargs: {0: again["model"]})
    monkeypatch.setattr(CameraSet, "from_reconstruction", classmethod(lambda cls, model, names=None: _cameras(model.c2w, rng, order=np.arange(len(model.c2w)))))
    run = SfmInputs(tmp_path, names, tmp_path, True, sfm_steps.SfmOptions(), tmp_path)
    log = [Attempt("plain SIFT", "40/40 registered")]
    sfm_attempts._check_repeatable(run, OrbitModel(true), log, True)
    assert log[-1].text == "repeat: mapped again (mapper seed 2): 100% of 40 common views agree within 1 deg and 1%"
    assert not log[-1].model and log[-1].line() == log[-1].text  # a comparison: no kept mark
    again["model"] = OrbitModel(_drifted(true, 2.0, slice(5, 19)))
    with pytest.raises(InputError, match="not repeatable"):
        sfm_attempts._check_repeatable(run, OrbitModel(true), log, True)
