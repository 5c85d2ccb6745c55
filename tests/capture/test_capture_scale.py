"""Metric scale in process-data: markers (ArUco, AprilTag) or a known length, triangulated with the poses.

The scenes (tests/capture/marker_scene.py) are rendered with known metric cameras; the poses are handed to
:func:`measure_scale` in a random similarity frame, as SfM would give them, so metres_per_unit is known.
One end-to-end run of process-data (real pycolmap SfM on 8 views of the marker scene, ~10 s) checks that
every file of the scene is rescaled to metres.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.capture.marker_scene import Marker, as_if_from_sfm, render_marker_scene
from tomato_nerf.capture.command import ImagesCommand
from tomato_nerf.capture.markers import detect_markers, marker_detector
from tomato_nerf.capture.process import ProcessSummary, SceneOptions
from tomato_nerf.capture.scale import ScaleOptions, measure_scale, resolve_point_pairs
from tomato_nerf.capture.sfm_steps import SfmOptions
from tomato_nerf.capture.triangulation import FrameCamera, frame_cameras, triangulate
from tomato_nerf.errors import InputError

SCALE_TOLERANCE = 0.002
"""Relative scale error the README claims for one marker (0.2 %); the measured errors here are 0.01 % or less."""


@pytest.fixture(scope="module")
def marker_scene(tmp_path_factory):
    """Two 0.10 m DICT_4X4_50 markers, 8 views at 320 x 240 (k1 = -0.04)."""
    return render_marker_scene(tmp_path_factory.mktemp("markers") / "images")


def _true_corners(marker: Marker) -> np.ndarray:
    """The 4 corners of a marker's black square on the ground (z = 0), metres."""
    angle = np.deg2rad(marker.angle_deg)
    rotation = np.array([[np.cos(angle), np.sin(angle)], [-np.sin(angle), np.cos(angle)]])
    local = np.array([[-0.5, 0.5], [0.5, 0.5], [0.5, -0.5], [-0.5, -0.5]]) * marker.size
    return np.c_[local @ rotation + np.asarray(marker.centre), np.zeros(4)]


def test_triangulation_follows_the_opengl_pose_and_colmap_pixel_conventions():
    """A camera at the origin with identity OpenGL c2w looks down -z with y up: (0, 0, -1) lands on (cx, cy),
    (0.1, 0.1, -1) right of and above it; a point seen by 3 distorted cameras triangulates back exactly."""
    transforms = {"fl_x": 200.0, "fl_y": 210.0, "cx": 80.0, "cy": 60.0, "k1": -0.1, "k2": 0.01, "p1": 0.001, "p2": 0.0,
                  "frames": [{"file_path": "images/a.png", "transform_matrix": np.eye(4).tolist()}]}
    camera = frame_cameras(transforms)["a.png"]
    assert np.allclose(camera.project(np.array([[0.0, 0.0, -1.0]])), [[80.0, 60.0]])
    right_up = camera.project(np.array([[0.1, 0.1, -1.0]]))[0]
    assert right_up[0] > 80 + 15 and right_up[1] < 60 - 15
    rng = np.random.default_rng(0)
    point = np.array([0.2, -0.1, 0.3])
    cameras = []
    for k in range(3):
        c2w = np.eye(4)
        c2w[:3, 3] = point + np.array([np.cos(k), np.sin(k), 0.0]) * 0.5 + np.array([0, 0, 1.0])
        transforms["frames"] = [{"file_path": f"images/{k}.png", "transform_matrix": c2w.tolist()}]
        cameras.append(frame_cameras(transforms)[f"{k}.png"])
    pixels = np.array([c.project(point[None])[0] for c in cameras])
    assert np.allclose(triangulate(cameras, pixels), point, atol=1e-9)
    assert not np.allclose(triangulate(cameras, pixels + rng.normal(0, 2, pixels.shape)), point, atol=1e-4)


def test_detected_corners_lie_on_the_true_projections(marker_scene):
    """Edge-line refinement in COLMAP's pixel convention: corners within a few hundredths of a pixel of where
    the true corners project (cornerSubPix alone is 0.18 px inwards here, OpenCV's convention 0.5 px off)."""
    from PIL import Image

    detector = marker_detector("DICT_4X4_50")
    errors = []
    for name, camera in frame_cameras(marker_scene.transforms).items():
        found = detect_markers(detector, np.asarray(Image.open(marker_scene.image_dir / name)), camera)
        assert sorted(found) == [0, 1]
        for marker in marker_scene.markers:
            projected = camera.project(_true_corners(marker))
            offsets = [np.linalg.norm(found[marker.marker_id] - np.roll(projected, k, 0), axis=1) for k in range(4)]
            errors.append(min(offsets, key=np.sum))  # whichever corner OpenCV calls its first
    errors = np.concatenate(errors)
    assert errors.mean() < 0.06 and errors.max() < 0.3


def _outward_side_offsets(found: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Signed distance (px) of the found corners from the true sides' lines, outwards positive: (4 sides, 2 ends)."""
    centre = true.mean(axis=0)
    offsets = []
    for k in range(4):
        start, end = true[k], true[(k + 1) % 4]
        normal = np.array([start[1] - end[1], end[0] - start[0]]) / np.linalg.norm(end - start)
        normal = normal if normal @ (start - centre) > 0 else -normal
        offsets.append([(found[k] - start) @ normal, (found[(k + 1) % 4] - start) @ normal])
    return np.array(offsets)


def test_small_markers_sides_are_not_pulled_towards_opencvs_corners(tmp_path: Path):
    """Markers ~15 px wide (cells of 2.5 px: the edge profile's dark and bright ends lie in the blur): one edge
    reading from OpenCV's corners keeps part of their inward error (measured: 0.12 px inside, the square 1.6 %
    small), the reading repeated until settled does not (0.007 px)."""
    from PIL import Image

    from tomato_nerf.capture.markers import edge_corners, linear_luminance

    scene = render_marker_scene(tmp_path / "images", size=(160, 120), focal=110.0)
    detector = marker_detector("DICT_4X4_50")
    settled, once = [], []
    for name, camera in frame_cameras(scene.transforms).items():
        image = np.asarray(Image.open(scene.image_dir / name))
        refined, plain = detect_markers(detector, image, camera), detect_markers(detector, image)
        for marker in scene.markers:
            if marker.marker_id not in refined or marker.marker_id not in plain:
                continue
            projected = camera.project(_true_corners(marker))
            first = min(range(4), key=lambda k: np.linalg.norm(refined[marker.marker_id] - np.roll(projected, k, 0), axis=1).sum())
            true = np.roll(projected, first, 0)  # in OpenCV's corner order
            assert np.linalg.norm(true[0] - true[1]) < 20.0
            settled.append(_outward_side_offsets(refined[marker.marker_id], true))
            one = edge_corners(linear_luminance(image), plain[marker.marker_id], camera, 6)
            once.append(_outward_side_offsets(one, true))
    assert len(settled) >= 12
    assert np.mean(once) < -0.05  # the case this guards: a single reading is biased here
    assert abs(np.mean(settled)) < 0.02


@pytest.mark.parametrize("sfm_scale", [0.21, 3.7])
def test_markers_give_metres_per_unit_within_0_2_percent(marker_scene, sfm_scale: float):
    """The README's 0.2 % (measured here: +0.010 % at both SfM scales)."""
    transforms = as_if_from_sfm(marker_scene.transforms, sfm_scale, seed=int(sfm_scale * 10))
    scale = measure_scale(marker_scene.image_dir, transforms, ScaleOptions(marker_size=0.10))
    assert scale is not None and scale.source == "aruco"
    assert abs(scale.metres_per_unit * sfm_scale - 1) < SCALE_TOLERANCE, scale.metres_per_unit * sfm_scale - 1
    assert scale.markers == 2 and scale.observations == 2 * 4 * 8  # every corner of both markers in every view
    assert 0 < scale.uncertainty < 0.005
    assert abs(scale.metres_per_unit * sfm_scale - 1) < 5 * scale.uncertainty + 1e-3  # the uncertainty is honest


def test_apriltag_36h11(tmp_path: Path):
    scene = render_marker_scene(
        tmp_path / "images", (Marker(5, (0.0, 0.0), 0.15, 10.0),), views=6, dictionary_name="DICT_APRILTAG_36h11"
    )
    transforms = as_if_from_sfm(scene.transforms, 2.0)
    scale = measure_scale(scene.image_dir, transforms, ScaleOptions(marker_size=0.15, marker_dictionary="DICT_APRILTAG_36h11"))
    assert scale.source == "apriltag" and scale.markers == 1
    assert abs(scale.metres_per_unit * 2.0 - 1) < SCALE_TOLERANCE, scale.metres_per_unit * 2.0 - 1  # measured +0.006 %


def test_known_length_between_two_picked_points(marker_scene):
    """P and Q (a corner of each marker) picked in 3 frames at their true pixels, rounded to 0.1 px."""
    transforms = as_if_from_sfm(marker_scene.transforms, 0.5)
    cameras = frame_cameras(marker_scene.transforms)
    ends = np.array([_true_corners(marker_scene.markers[0])[0], _true_corners(marker_scene.markers[1])[2]])
    names = sorted(cameras)[:3]
    pairs = []
    for name in names:
        (px, py), (qx, qy) = np.round(cameras[name].project(ends) - 0.5, 1)  # as a viewer shows them
        pairs.append((name, px, py, qx, qy))
    options = ScaleOptions(known_length=float(np.linalg.norm(ends[0] - ends[1])), known_length_points=tuple(pairs))
    options.check()
    pixels = resolve_point_pairs(options.known_length_points, names, names, (320, 240), (320, 240))
    scale = measure_scale(marker_scene.image_dir, transforms, options, pixels)
    assert scale.source == "known-length" and scale.uncertainty is not None
    assert abs(scale.metres_per_unit * 0.5 - 1) < SCALE_TOLERANCE, scale.metres_per_unit * 0.5 - 1  # measured -0.006 %


def test_known_length_points_by_source_name_are_resized_with_the_frame():
    pixels = resolve_point_pairs([("IMG_1.jpg", 99.5, 49.5, 0.0, 0.0)], ["frame_00001.png"], ["IMG_1.jpg"], (320, 240), (640, 480))
    assert np.allclose(pixels["frame_00001.png"], [[50.0, 25.0], [0.25, 0.25]])
    with pytest.raises(InputError, match="no frame or source image called IMG_2.jpg"):
        resolve_point_pairs([("IMG_2.jpg", 1, 1, 2, 2)], ["frame_00001.png"], ["IMG_1.jpg"], (320, 240), (640, 480))


@pytest.mark.parametrize(
    "options, message",
    [
        (ScaleOptions(marker_size=0.0), "--marker-size must be > 0"),
        (ScaleOptions(marker_size=-0.1), "--marker-size must be > 0"),
        (ScaleOptions(known_length=0.3), "go together"),
        (ScaleOptions(known_length=0.3, known_length_points=(("a.png", 1, 2, 3, 4),)), "a point needs >= 2 views"),
        (ScaleOptions(marker_size=0.1, known_length=0.3, known_length_points=(("a", 1, 2, 3, 4), ("b", 1, 2, 3, 4))), "both set a scale"),
    ],
)
def test_bad_scale_flags_are_one_input_error(options: ScaleOptions, message: str):
    with pytest.raises(InputError, match=message):
        options.check()


def test_no_marker_in_any_frame(marker_scene):
    """The 4x4 markers are not in the 6x6 dictionary."""
    with pytest.raises(InputError, match="no DICT_6X6_250 marker found in any of the 8 registered frames"):
        measure_scale(marker_scene.image_dir, marker_scene.transforms, ScaleOptions(marker_size=0.1, marker_dictionary="DICT_6X6_250"))


def test_marker_in_one_frame_only(marker_scene):
    transforms = dict(marker_scene.transforms, frames=marker_scene.transforms["frames"][:1])
    with pytest.raises(InputError, match="found in only one registered frame"):
        measure_scale(marker_scene.image_dir, transforms, ScaleOptions(marker_size=0.1))


def test_markers_of_different_sizes_are_refused(tmp_path: Path):
    scene = render_marker_scene(
        tmp_path / "images", (Marker(0, (0.0, 0.0), 0.10, 20.0), Marker(1, (0.17, -0.10), 0.12, -35.0)), views=6
    )
    with pytest.raises(InputError, match=r"edges disagree by 1\d\.\d % \(> 5 %; at the median scale marker 0 measures 0\.09\d m, marker 1 measures 0\.1[01]\d m\)"):
        measure_scale(scene.image_dir, scene.transforms, ScaleOptions(marker_size=0.1))


def test_summary_says_relative_units_without_a_scale_source():
    summary = ProcessSummary(8, 8, 8, 0, 8, 0.5, 100, 1.0, [1.0, 1.0, 1.0], None, "none", (320, 240), 1.0)
    assert summary.scale_row().startswith("relative units") and summary.units == "SfM units"


def test_cli_bad_marker_size_is_one_line_and_nothing_written(tmp_path: Path, marker_scene):
    result = subprocess.run(
        [sys.executable, "-m", "tomato_nerf.cli", "process-data", "images", "--data", str(marker_scene.image_dir),
         "--output-dir", str(tmp_path / "out"), "--marker-size", "-1"],
        capture_output=True, text=True, timeout=120,
    )
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "--marker-size must be > 0" in result.stderr
    assert not (tmp_path / "out").exists()


def test_known_length_points_naming_no_frame_fail_before_sfm(tmp_path: Path, marker_scene, monkeypatch):
    from tomato_nerf.capture import process

    monkeypatch.setattr(process, "run_sfm", lambda *args, **kwargs: pytest.fail("SfM ran"))
    points = (("frame_00001.png", 10, 10, 20, 20), ("IMG_9.jpg", 10, 10, 20, 20))
    command = ImagesCommand(
        data=marker_scene.image_dir, output_dir=tmp_path / "out", scale=ScaleOptions(known_length=0.2, known_length_points=points)
    )
    with pytest.raises(InputError, match="no frame or source image called IMG_9.jpg"):
        command.run()
    assert not (tmp_path / "out").exists()


def test_process_data_writes_a_metric_scene(tmp_path: Path, marker_scene):
    """Real SfM on the 8 views, then --marker-size 0.10: poses, sparse points, sparse depth and the COLMAP
    model in metres (camera distances and depths as in the metric truth, within SCALE_TOLERANCE)."""
    import pycolmap

    output = tmp_path / "scene"
    summary = ImagesCommand(
        data=marker_scene.image_dir, output_dir=output, scene=SceneOptions(mask_method="none", pyramid=()),
        scale=ScaleOptions(marker_size=0.10), sfm=SfmOptions(num_threads=2),
    ).run()
    transforms = json.loads((output / "transforms.json").read_text())
    record = transforms["metric_scale"]
    assert record["metres_per_unit"] == 1.0 and record["source"] == "aruco" and record["markers"] == 2
    assert summary.metric_scale == record and summary.scale_row().startswith("metres")
    sources = json.loads((output / "process_data.json").read_text())["frames"]
    recovered = {sources[Path(f["file_path"]).name]: np.array(f["transform_matrix"]) for f in transforms["frames"]}
    true = {Path(f["file_path"]).name: np.array(f["transform_matrix"]) for f in marker_scene.transforms["frames"]}
    names = sorted(true)
    assert sorted(recovered) == names

    def distances(poses):
        centres = np.array([poses[name][:3, 3] for name in names])
        return np.linalg.norm(centres[:, None] - centres[None], axis=-1)[np.triu_indices(len(names), 1)]

    assert np.median(distances(recovered) / distances(true)) == pytest.approx(1.0, abs=SCALE_TOLERANCE)
    # sparse depth (z along the optical axis) of one frame against the true ground plane's depth there
    frame = next(f for f in transforms["frames"] if sources[Path(f["file_path"]).name] == names[0])
    table = np.load(output / frame["sparse_depth_path"])
    camera: FrameCamera = frame_cameras(marker_scene.transforms)[names[0]]
    rays = np.c_[camera.normalised(table[:, :2]), np.ones(len(table))]
    c2w = np.linalg.inv(np.r_[camera.cam_from_world, [[0, 0, 0, 1]]])
    true_depth = -c2w[2, 3] / (rays @ c2w[:3, :3].T)[:, 2]  # z-depth where the ray meets z = 0
    assert np.median(table[:, 2] / true_depth) == pytest.approx(1.0, abs=SCALE_TOLERANCE)
    model = pycolmap.Reconstruction(output / "colmap" / "sparse" / "0")
    centres = {image.name: image.projection_center() for image in model.images.values()}
    first, second = (sorted(centres)[k] for k in (0, 1))
    colmap_distance = np.linalg.norm(centres[first] - centres[second])
    ours = {Path(f["file_path"]).name: np.array(f["transform_matrix"])[:3, 3] for f in transforms["frames"]}
    assert colmap_distance == pytest.approx(np.linalg.norm(ours[first] - ours[second]), rel=1e-6)


def test_process_data_known_length_on_resized_frames(tmp_path: Path, marker_scene):
    """--known-length with points picked in 3 source images (320 x 240 pixels) while process-data resizes the
    frames to 240 x 180: the camera distances come out in metres within SCALE_TOLERANCE."""
    cameras = frame_cameras(marker_scene.transforms)
    ends = np.array([_true_corners(marker_scene.markers[0])[0], _true_corners(marker_scene.markers[1])[2]])
    pairs = []
    for name in sorted(cameras)[::3]:
        (px, py), (qx, qy) = np.round(cameras[name].project(ends) - 0.5, 1)
        pairs.append((name, float(px), float(py), float(qx), float(qy)))
    output = tmp_path / "scene"
    ImagesCommand(
        data=marker_scene.image_dir, output_dir=output, max_size=240, scene=SceneOptions(mask_method="none", pyramid=()),
        scale=ScaleOptions(known_length=float(np.linalg.norm(ends[0] - ends[1])), known_length_points=tuple(pairs)),
        sfm=SfmOptions(num_threads=2),
    ).run()
    transforms = json.loads((output / "transforms.json").read_text())
    assert transforms["metric_scale"]["source"] == "known-length" and transforms["metric_scale"]["frames"] == 3
    assert transforms["w"] == 240
    centres = {Path(f["file_path"]).name: np.array(f["transform_matrix"])[:3, 3] for f in transforms["frames"]}
    true = {name: np.linalg.inv(np.r_[camera.cam_from_world, [[0, 0, 0, 1]]])[:3, 3] for name, camera in cameras.items()}
    names = sorted(set(centres) & set(true))
    assert len(names) >= 6
    ratios = [np.linalg.norm(centres[a] - centres[b]) / np.linalg.norm(true[a] - true[b]) for a in names for b in names if a < b]
    assert np.median(ratios) == pytest.approx(1.0, abs=SCALE_TOLERANCE)
