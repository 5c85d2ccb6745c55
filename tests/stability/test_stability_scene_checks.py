"""The content checks of :mod:`tomato_nerf.checks.scene_content` and :mod:`tomato_nerf.checks.camera_layout` on hand-made inputs
(fast: no ns-train)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tests.data.data_scene_factory import look_at_c2w, make_sphere_scene
from tests.stability.degenerate_scenes import logged
from tomato_nerf.checks import camera_layout as layout
from tomato_nerf.checks import scene_content as checks
from tomato_nerf.errors import InputError


def orbit(count: int = 12, radius: float = 4.0, looking_in: bool = True) -> np.ndarray:
    """[count, 3, 4] cameras on a tilted circle looking at (or away from) the origin."""
    poses = []
    for index in range(count):
        angle = 2 * math.pi * index / count
        position = radius * np.array([math.cos(angle), math.sin(angle), 0.3 + 0.2 * (index % 2)])
        pose = look_at_c2w(position)
        if not looking_in:
            pose[:3, 1:3] *= -1.0
        poses.append(pose[:3])
    return np.array(poses)


def pinhole(count: int, size: int = 32, fov_deg: float = 45.0):
    focal = 0.5 * size / math.tan(math.radians(fov_deg) / 2)
    return np.tile([focal, focal, size / 2, size / 2], (count, 1)), np.tile([size, size], (count, 1))


# ------------------------------------------------------------------------------------------ centres
def test_centres_point_line_plane_volume():
    rng = np.random.default_rng(0)
    base = np.array([100.0, -20.0, 5.0])  # far from the origin: the tolerances are relative
    assert layout.centre_span(np.tile(base, (10, 1)) + 1e-9 * rng.normal(size=(10, 3)))[0] == "point"
    along = np.linspace(-1, 1, 10)[:, None] * np.array([1.0, 2.0, 0.5])
    assert layout.centre_span(base + along + 1e-4 * rng.normal(size=(10, 3)))[0] == "line"
    kind, values = layout.centre_span(orbit()[:, :, 3])
    assert kind == "volume" and values[1] > 0.5 * values[0]  # the tilted orbit is not flat to 1 %
    circle = orbit()[:, :, 3] * np.array([1.0, 1.0, 0.0])
    assert layout.centre_span(circle)[0] == "plane"
    assert layout.centre_span(base + rng.normal(size=(20, 3)))[0] == "volume"
    # two centres are always a line; three off a line are not
    assert layout.centre_span(np.array([[0.0, 0, 0], [1, 0, 0]]))[0] == "line"
    assert layout.centre_span(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]))[0] == "plane"


def test_duplicate_poses_are_found_and_near_ones_are_not():
    poses = orbit(8)
    poses[5] = poses[2]
    poses[6] = poses[2].copy()
    poses[6][:, 3] += 1e-3  # 1 mm on a 4 m orbit: a different viewpoint
    assert layout.duplicate_poses(poses) == [5]


# ------------------------------------------------------------------------------------------ overlap
def test_an_orbit_overlaps_and_turned_cameras_look_away(tmp_path: Path):
    intrinsics, sizes = pinhole(12)
    fraction, point = layout.common_view(orbit(), intrinsics, sizes)
    assert fraction == 1.0 and np.linalg.norm(point) < 0.5  # every camera sees the orbit's centre
    outward = orbit(looking_in=False)
    assert layout.common_view(outward, intrinsics, sizes)[0] < layout.MIN_OVERLAP_FRACTION
    frames = layout.Frames(list(range(12)), [f"f{i}.png" for i in range(12)], outward, intrinsics, sizes)
    with pytest.raises(InputError, match="look away from the region they surround.*2nd and 3rd columns negated"):
        layout.check_overlap(frames, tmp_path / "transforms.json")


def test_forward_facing_cameras_overlap_far_away():
    """LLFF-like: parallel axes on a small plane, the scene a few baselines away."""
    poses = np.array([look_at_c2w((x, y, 0.0), (x, y, -1.0), up=(0, 1, 0))[:3] for x in (-0.2, 0, 0.2) for y in (-0.1, 0.1)])
    intrinsics, sizes = pinhole(len(poses))
    assert layout.common_view(poses, intrinsics, sizes)[0] == 1.0


# ------------------------------------------------------------------------------------------ splits
@pytest.mark.parametrize("count, train, eval_", [(1, 1, 0), (9, 9, 0), (10, 9, 1), (20, 18, 2)])
def test_nerfstudio_fraction_split(count: int, train: int, eval_: int):
    meta = {"frames": [{"file_path": f"images/{index:03d}.png"} for index in range(count)]}
    i_train, i_eval = checks.split_indices(meta)
    assert (len(i_train), len(i_eval)) == (train, eval_) and not set(i_train) & set(i_eval)


def test_too_few_frames_says_how_many(tmp_path: Path):
    with pytest.raises(InputError, match=r"1 frame: .*0\.9\) gives 1 training and 0 eval .* capture at least 3 frames"):
        checks.check_frame_counts(1, 1, 0, {}, None, tmp_path / "transforms.json")
    # no eval frame: nerfstudio trains (measured), so only a warning, saying how many frames would give one
    (warning,) = checks.check_frame_counts(9, 9, 0, {}, None, tmp_path / "transforms.json")
    assert "9 frames" in warning and "training goes on" in warning and "capture at least 10 frames" in warning

    class Interval:
        eval_mode, eval_interval = "interval", 4

    with pytest.raises(InputError, match=r"eval_mode interval.* capture at least 4 frames"):
        checks.check_frame_counts(2, 1, 1, {}, Interval(), tmp_path / "transforms.json")
    assert checks.check_frame_counts(10, 9, 1, {}, None, tmp_path / "transforms.json") == []  # enough


# ------------------------------------------------------------------------------------------ masks, images
@pytest.fixture
def masked_scene(tmp_path: Path) -> Path:
    return make_sphere_scene(tmp_path / "scene", views=(12, 2, 2), mode="masks")


def _blank(scene: Path, key: str, indices, value=0) -> None:
    frames = json.loads((scene / "transforms.json").read_text())["frames"]
    for index in indices:
        path = scene / frames[index][key]
        with Image.open(path) as image:
            mode, size = image.mode, image.size
        Image.new(mode, size, value if mode == "L" else (value,) * len(mode)).save(path)


def test_a_good_scene_passes_without_warnings(masked_scene: Path):
    assert checks.check_scene_content(masked_scene) == []


def test_a_few_empty_masks_warn_nearly_all_are_fatal(masked_scene: Path):
    _blank(masked_scene, "mask_path", [2, 7])
    warnings = checks.check_scene_content(masked_scene)
    assert len(warnings) == 1 and "masks are empty" in warnings[0] and "frame 2 (images/frame_002.png)" in warnings[0]
    _blank(masked_scene, "mask_path", range(1, 12))  # 11 of the 12 training masks: >= 90 %
    with pytest.raises(InputError, match=r"masks are empty \(no plant pixel\) on 11 of 12 training frames"):
        checks.check_scene_content(masked_scene)


def test_full_masks_and_constant_images(masked_scene: Path):
    _blank(masked_scene, "mask_path", [4], value=255)
    _blank(masked_scene, "file_path", [6], value=128)
    warnings = checks.check_scene_content(masked_scene)
    assert any("all plant" in w and "frame 4 " in w for w in warnings)
    assert any("one colour" in w and "frame 6 " in w for w in warnings)
    _blank(masked_scene, "file_path", range(16), value=128)
    with pytest.raises(InputError, match="images are one colour"):
        checks.check_scene_content(masked_scene)


def test_masks_that_disagree_with_the_cameras_are_fatal_here_and_in_the_scene_model(masked_scene: Path):
    from nerfstudio.data.dataparsers.nerfstudio_dataparser import NerfstudioDataParserConfig

    from tomato_nerf.data.multiscale_datamanager import TomatoDataManagerConfig, store_scene_model

    frames = json.loads((masked_scene / "transforms.json").read_text())["frames"]
    for index, frame in enumerate(frames):  # the sphere's masks shifted by half the image, each a different way
        with Image.open(masked_scene / frame["mask_path"]) as mask:
            array = np.roll(np.asarray(mask), shift=16, axis=index % 2)
        Image.fromarray(array).save(masked_scene / frame["mask_path"])
    with pytest.raises(InputError, match="masks do not agree with the cameras"):
        checks.check_scene_content(masked_scene)
    config = TomatoDataManagerConfig(data=masked_scene, dataparser=NerfstudioDataParserConfig())
    with pytest.raises(InputError, match="masks do not agree with the cameras: the masks' visual hull is empty"):
        store_scene_model(config)


def test_masks_shifted_between_views_are_refused_before_training(masked_scene: Path):
    """Each mask moved by a tenth of the frame, alternately left and right: the hull is not empty, but most of
    every mask lies where the other views do not put the sphere."""
    frames = json.loads((masked_scene / "transforms.json").read_text())["frames"]
    for index, frame in enumerate(frames):
        with Image.open(masked_scene / frame["mask_path"]) as mask:
            array = np.asarray(mask)
        shift = max(1, array.shape[1] // 10)
        Image.fromarray(np.roll(array, shift if index % 2 else -shift, axis=1)).save(masked_scene / frame["mask_path"])
    with pytest.raises(InputError, match=r"the masks contradict each other across views: in the median frame only \d+ %"):
        checks.check_scene_content(masked_scene)


def test_the_scene_model_leaves_empty_masks_out_of_the_hull(masked_scene: Path):
    from nerfstudio.data.dataparsers.nerfstudio_dataparser import NerfstudioDataParserConfig

    from tomato_nerf.data.multiscale_datamanager import TomatoDataManagerConfig, store_scene_model

    _blank(masked_scene, "mask_path", [3])
    model = store_scene_model(TomatoDataManagerConfig(data=masked_scene, dataparser=NerfstudioDataParserConfig()))
    assert model.plant_box_source == "masks" and "11 masks" in model.reason


# ------------------------------------------------------------------------------------------ writers
def test_process_data_never_writes_a_scene_ns_train_refuses(tmp_path: Path, masked_scene: Path):
    """An LLFF import whose poses are all the same: refused at the end, nothing left behind."""
    from tomato_nerf.capture.command import LlffCommand
    from tomato_nerf.capture.process import SceneOptions

    llff = tmp_path / "llff"
    (llff / "images").mkdir(parents=True)
    frames = json.loads((masked_scene / "transforms.json").read_text())["frames"]
    for index, frame in enumerate(frames):
        Image.open(masked_scene / frame["file_path"]).save(llff / "images" / f"{index:03d}.png")
    pose = np.zeros((3, 5))
    pose[:, :4] = np.array([[0.0, 1, 0, 0.5], [1, 0, 0, 0.5], [0, 0, -1, 3]])
    pose[:, 4] = [32, 32, 38.6]
    rows = np.tile(np.concatenate([pose.reshape(-1), [1.0, 10.0]]), (len(frames), 1))
    np.save(llff / "poses_bounds.npy", rows)
    output = tmp_path / "out"
    options = SceneOptions(mask_method="none", sparse_depth=False, pyramid=())
    with pytest.raises(InputError, match=r"out: the scene would not train: transforms.json: all 15 training cameras are at the same position") as error:
        LlffCommand(data=llff, output_dir=output, scene=options).run()
    assert str(output) in str(error.value) and ".partial" not in str(error.value)
    assert sorted(path.name for path in tmp_path.iterdir()) == ["llff", "scene"]


def test_synth_writes_a_too_small_scene_with_a_warning(tmp_path: Path, capsys):
    from tomato_nerf.synth import make_scene

    info = make_scene(tmp_path / "s", views=2, res=8, gt_points=500, supersample=1)
    assert info.transforms.exists()
    out = logged(capsys.readouterr().out)
    assert "warning: ns-train will refuse this scene" in out and "1 training and 1 eval frames" in out
