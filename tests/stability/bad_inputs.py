"""Malformed inputs for every command, made from a good tiny scene: each a function (tmp, scene) -> Case.

A :class:`Case` holds the command line to run, the output folder that must be left as it was, and what
the one-line error must name (a file) and say (a regex). ``{tmp}`` / ``{scene}`` in the argv are filled
in by the builders, so a table row reads as the command a user would type.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Dict, List, Optional, Tuple

import numpy as np
from PIL import Image


@dataclass
class Case:
    argv: List[str]
    """Arguments after the program name (``ns-train`` or ``tomato-nerf``)."""
    names: str
    """A file or folder the error line must mention (its name, not necessarily the full path)."""
    says: str
    """A regex the error line must match."""
    output: Path
    """Output folder of the command: must be left exactly as it was."""
    extra_watch: List[Path] = field(default_factory=list)


Builder = Callable[[Path, Path], Case]


# ------------------------------------------------------------------------------------------- snapshots
def snapshot(folder: Path) -> Dict[str, Tuple[int, int]]:
    """Every path under ``folder`` (and the folder's siblings' names) with (size, mtime_ns)."""
    state: Dict[str, Tuple[int, int]] = {}
    if folder.exists():
        for path in [folder, *folder.rglob("*")]:
            stat = path.lstat()
            state[str(path)] = (stat.st_size if path.is_file() else -1, stat.st_mtime_ns)
    parent = folder.parent
    while not parent.exists():
        parent = parent.parent
    if parent.is_dir():
        state.update({f"sibling:{name}": (0, 0) for name in os.listdir(parent)})
    return state


# ------------------------------------------------------------------------------------------- scenes
def copy_scene(scene: Path, tmp: Path, name: str = "scene") -> Path:
    target = tmp / name
    shutil.copytree(scene, target, ignore=shutil.ignore_patterns("depth", "gt_points.ply", "preview.png"))
    return target


def edit_transforms(scene: Path, edit: Callable[[dict], None]) -> Path:
    path = scene / "transforms.json"
    meta = json.loads(path.read_text())
    edit(meta)
    path.write_text(json.dumps(meta))  # json.dumps writes NaN as the literal NaN, as a broken tool would
    return path


def frame_file(scene: Path, index: int, key: str = "file_path") -> Path:
    return scene / json.loads((scene / "transforms.json").read_text())["frames"][index][key]


def write_ply(path: Path, points: np.ndarray) -> Path:
    header = f"ply\nformat ascii 1.0\nelement vertex {len(points)}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    path.write_text(header + "".join(f"{x} {y} {z}\n" for x, y, z in points))
    return path


# ------------------------------------------------------------------------------------------- ns-train
def _train(method: str, data: Path, tmp: Path, *extra: str, output: Optional[Path] = None) -> List[str]:
    output = output or tmp / "runs"
    return [method, "--data", str(data), "--output-dir", str(output), "--vis", "tensorboard",
            "--machine.device-type", "cpu", "--max-num-iterations", "2", *extra]


def train_case(method: str, break_scene: Callable[[Path], Tuple[str, str]], *extra: str) -> Builder:
    """A builder: copy the scene, break it (returns the name to mention and the regex), ns-train it."""

    def build(tmp: Path, scene: Path) -> Case:
        bad = copy_scene(scene, tmp)
        names, says = break_scene(bad)
        return Case(_train(method, bad, tmp, *extra), names, says, tmp / "runs")

    return build


def no_transforms(scene: Path):
    (scene / "transforms.json").unlink()
    return "transforms.json", r"no transforms\.json here"


def truncated_json(scene: Path):
    path = scene / "transforms.json"
    path.write_text(path.read_text()[:200])
    return "transforms.json", r"not valid JSON"


def no_frames(scene: Path):
    edit_transforms(scene, lambda meta: meta.update(frames=[]))
    return "transforms.json", r"has no frames"


def image_missing(scene: Path):
    path = frame_file(scene, 3)
    path.unlink()
    return path.name, r"image file is missing"


def image_not_an_image(scene: Path):
    path = frame_file(scene, 2)
    path.write_bytes(b"this is a text file, not a PNG\n" * 20)
    return path.name, r"not an image"


def image_truncated(scene: Path):
    path = frame_file(scene, 5)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    return path.name, r"corrupt|truncated"


def image_wrong_size(scene: Path):
    path = frame_file(scene, 1)
    Image.open(path).convert("RGB").resize((20, 24)).save(path)
    return path.name, r"image is 20x24 but transforms\.json says w x h = 32x32"


def mask_wrong_size(scene: Path):
    path = frame_file(scene, 4, "mask_path")
    Image.open(path).resize((16, 16)).save(path)
    return path.name, r"mask is 16x16 but its image is 32x32"


def mask_rgb(scene: Path):
    path = frame_file(scene, 6, "mask_path")
    Image.open(path).convert("RGB").save(path)
    return path.name, r"mask has 3 channels"


def mask_on_some_frames(scene: Path):
    edit_transforms(scene, lambda meta: meta["frames"][7].pop("mask_path"))
    return "transforms.json", r"frame 7 .* has no mask_path"


def nan_in_pose(scene: Path):
    edit_transforms(scene, lambda meta: meta["frames"][2]["transform_matrix"][1].__setitem__(3, float("nan")))
    return "transforms.json", r"transform_matrix of frame 2 .* contains NaN"


def non_rigid_pose(scene: Path):
    def scale(meta):
        matrix = np.array(meta["frames"][9]["transform_matrix"])
        matrix[:3, :3] *= 2.0
        meta["frames"][9]["transform_matrix"] = matrix.tolist()

    edit_transforms(scene, scale)
    return "transforms.json", r"frame 9 .* not a rigid camera pose"


def pose_3x3(scene: Path):
    edit_transforms(scene, lambda meta: meta["frames"][0].update(transform_matrix=np.eye(3).tolist()))
    return "transforms.json", r"not a 4x4 \(or 3x4\) matrix"


def zero_focal(scene: Path):
    edit_transforms(scene, lambda meta: meta.update(fl_x=0.0))
    return "transforms.json", r"'fl_x' of frame 0 .* is 0\.0; it must be > 0"


def unknown_camera_model(scene: Path):
    edit_transforms(scene, lambda meta: meta.update(camera_model="BROWN_CONRADY_9"))
    return "transforms.json", r"unknown camera_model 'BROWN_CONRADY_9'"


def unknown_split_file(scene: Path):
    edit_transforms(scene, lambda meta: meta["val_filenames"].append("images/not_there.png"))
    return "transforms.json", r"'val_filenames' names 1 file"


def empty_point_cloud(scene: Path):
    write_ply(scene / "sparse_pc.ply", np.zeros((0, 3)))
    edit_transforms(scene, lambda meta: meta.update(ply_file_path="sparse_pc.ply"))
    return "sparse_pc.ply", r"point cloud has no points"


def train_data_is_a_file(tmp: Path, scene: Path) -> Case:
    cloud = write_ply(tmp / "cloud.ply", np.random.default_rng(0).normal(size=(10, 3)))
    return Case(_train("tiny-nerf", cloud, tmp), "cloud.ply", r"is a \.ply file, not a scene folder", tmp / "runs")


def train_data_missing(tmp: Path, scene: Path) -> Case:
    return Case(_train("tomato-nerf", tmp / "no_such_scene", tmp), "no_such_scene", r"does not exist", tmp / "runs")


def train_output_under_a_file(tmp: Path, scene: Path) -> Case:
    blocker = tmp / "not_a_folder"
    blocker.write_text("a file where a folder should be")
    output = blocker / "runs"
    return Case(_train("tiny-nerf", scene, tmp, output=output), "not_a_folder", r"is a file, not a folder", output,
                extra_watch=[blocker])


NS_TRAIN_CASES: Dict[str, Builder] = {
    "tiny-nerf/missing-transforms": train_case("tiny-nerf", no_transforms),
    "tomato-nerf/truncated-transforms": train_case("tomato-nerf", truncated_json),
    "tiny-nerf/no-frames": train_case("tiny-nerf", no_frames),
    "tomato-nerf/image-missing": train_case("tomato-nerf", image_missing),
    "tiny-nerf/image-missing": train_case("tiny-nerf", image_missing),
    "tiny-nerf/image-not-an-image": train_case("tiny-nerf", image_not_an_image),
    "tomato-nerf/image-truncated": train_case("tomato-nerf", image_truncated),
    "tiny-nerf/image-wrong-size": train_case("tiny-nerf", image_wrong_size),
    "tomato-nerf/mask-wrong-size": train_case("tomato-nerf", mask_wrong_size),
    "tomato-nerf/mask-not-single-channel": train_case("tomato-nerf", mask_rgb),
    "tiny-nerf/mask-on-some-frames": train_case("tiny-nerf", mask_on_some_frames),
    "tiny-nerf/nan-in-pose": train_case("tiny-nerf", nan_in_pose),
    "tomato-nerf/non-rigid-pose": train_case("tomato-nerf", non_rigid_pose),
    "tiny-nerf/pose-3x3": train_case("tiny-nerf", pose_3x3),
    "tomato-nerf/zero-focal": train_case("tomato-nerf", zero_focal),
    "tiny-nerf/unknown-camera-model": train_case("tiny-nerf", unknown_camera_model),
    "tomato-nerf/unknown-split-file": train_case("tomato-nerf", unknown_split_file),
    "tomato-nerf/empty-point-cloud": train_case(
        "tomato-nerf", empty_point_cloud, "nerfstudio-data", "--load-3D-points", "True"
    ),
    "tiny-nerf/data-is-a-ply-file": train_data_is_a_file,
    "tomato-nerf/data-missing": train_data_missing,
    "tiny-nerf/output-under-a-file": train_output_under_a_file,
}


# ------------------------------------------------------------------------------------------- tomato-nerf
def synth_output_is_a_file(tmp: Path, scene: Path) -> Case:
    target = tmp / "scene.png"
    target.write_bytes(b"\x89PNG not really")
    return Case(["synth", str(target), "--views", "8", "--res", "16"], "scene.png", r"exists and is not a folder", target)


def synth_output_under_a_file(tmp: Path, scene: Path) -> Case:
    blocker = tmp / "blocker.txt"
    blocker.write_text("x")
    return Case(["synth", str(blocker / "scene"), "--views", "8", "--res", "16"], "blocker.txt", r"not a folder",
                blocker / "scene", extra_watch=[blocker])


def synth_over_a_training_scene(tmp: Path, scene: Path) -> Case:
    """A process-data / ns-data scene (no scene.json) must not be replaced by a synthetic one."""
    target = copy_scene(scene, tmp, "my_capture")
    (target / "scene.json").unlink()
    return Case(["synth", str(target), "--views", "8", "--res", "16"], "my_capture", r"not an earlier synth scene", target)


def process_images_missing_folder(tmp: Path, scene: Path) -> Case:
    out = tmp / "out"
    return Case(["process-data", "images", "--data", str(tmp / "photos"), "--output-dir", str(out)], "photos",
                r"does not exist|not found|no such", out)


def one_photo_folder(tmp: Path, scene: Path) -> Path:
    """tmp/photos holding one good frame of the scene (an input that passes, so the output is what is tested)."""
    photos = tmp / "photos"
    photos.mkdir()
    shutil.copy(frame_file(scene, 0), photos / "a.png")
    return photos


def process_images_wrong_file_types(tmp: Path, scene: Path) -> Case:
    photos = tmp / "photos"
    photos.mkdir()
    for index in range(3):
        (photos / f"note_{index}.txt").write_text("not a photo")
    out = tmp / "out"
    return Case(["process-data", "images", "--data", str(photos), "--output-dir", str(out)], "photos",
                r"no images|image", out)


def process_images_corrupt_photo(tmp: Path, scene: Path) -> Case:
    photos = tmp / "photos"
    photos.mkdir()
    for index in range(4):
        shutil.copy(frame_file(scene, index), photos / f"img_{index}.png")
    (photos / "img_2.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 40)
    out = tmp / "out"
    return Case(["process-data", "images", "--data", str(photos), "--output-dir", str(out)], "img_2.png",
                r"corrupt|cannot|not .*image|unreadable", out)


def process_video_not_a_video(tmp: Path, scene: Path) -> Case:
    video = tmp / "plant.mp4"
    video.write_bytes(b"definitely not an mp4 " * 100)
    out = tmp / "out"
    return Case(["process-data", "video", "--data", str(video), "--output-dir", str(out)], "plant.mp4",
                r"video|decode|read", out)


def process_llff_without_poses(tmp: Path, scene: Path) -> Case:
    llff = tmp / "fern"
    (llff / "images").mkdir(parents=True)
    shutil.copy(frame_file(scene, 0), llff / "images" / "a.png")
    out = tmp / "out"
    return Case(["process-data", "llff", "--data", str(llff), "--output-dir", str(out)], "poses_bounds.npy",
                r"poses_bounds\.npy", out)


def process_output_holds_another_scene(tmp: Path, scene: Path) -> Case:
    photos = one_photo_folder(tmp, scene)
    out = copy_scene(scene, tmp, "someone_elses_scene")
    return Case(["process-data", "images", "--data", str(photos), "--output-dir", str(out)], "someone_elses_scene",
                r"already holds other files", out)


def process_output_under_a_file(tmp: Path, scene: Path) -> Case:
    photos = one_photo_folder(tmp, scene)
    blocker = tmp / "blocker"
    blocker.write_text("a file where a folder should be")
    out = blocker / "scene"
    return Case(["process-data", "images", "--data", str(photos), "--output-dir", str(out)], "blocker",
                r"is a file, not a folder", out, extra_watch=[blocker])


def compare_pred_missing(tmp: Path, scene: Path) -> Case:
    ref = write_ply(tmp / "ref.ply", np.random.default_rng(0).normal(size=(200, 3)))
    out = tmp / "report"
    return Case(["compare", str(tmp / "pred.ply"), str(ref), "--output-dir", str(out)], "pred.ply", r"does not exist", out)


def compare_wrong_file_type(tmp: Path, scene: Path) -> Case:
    pred = write_ply(tmp / "pred.ply", np.random.default_rng(0).normal(size=(200, 3)))
    mesh = tmp / "scan.obj"
    mesh.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    out = tmp / "report"
    return Case(["compare", str(pred), str(mesh), "--output-dir", str(out)], "scan.obj", r"unsupported .* file type '\.obj'", out)


def compare_empty_cloud(tmp: Path, scene: Path) -> Case:
    pred = write_ply(tmp / "pred.ply", np.zeros((0, 3)))
    ref = write_ply(tmp / "ref.ply", np.random.default_rng(0).normal(size=(200, 3)))
    out = tmp / "report"
    return Case(["compare", str(pred), str(ref), "--output-dir", str(out)], "pred.ply", r"no points", out)


def compare_nan_points(tmp: Path, scene: Path) -> Case:
    points = np.random.default_rng(0).normal(size=(200, 3))
    points[17] = np.nan
    ref = tmp / "ref.xyz"
    ref.write_text("".join(f"{x} {y} {z}\n" for x, y, z in points))
    pred = write_ply(tmp / "pred.ply", np.random.default_rng(1).normal(size=(200, 3)))
    out = tmp / "report"
    return Case(["compare", str(pred), str(ref), "--output-dir", str(out)], "ref.xyz", r"1 of 200 points with NaN", out)


def compare_output_under_a_file(tmp: Path, scene: Path) -> Case:
    rng = np.random.default_rng(0)
    pred = write_ply(tmp / "pred.ply", rng.normal(size=(300, 3)))
    ref = write_ply(tmp / "ref.ply", rng.normal(size=(300, 3)))
    blocker = tmp / "report.md"
    blocker.write_text("an earlier report, as a file")
    out = blocker / "report"
    return Case(["compare", str(pred), str(ref), "--output-dir", str(out), "--sor-neighbors", "0"], "report.md",
                r"is a file, not a folder|not a folder", out, extra_watch=[blocker])


def demo_output_holds_other_files(tmp: Path, scene: Path) -> Case:
    out = copy_scene(scene, tmp, "my_results")
    return Case(["demo", "--output-dir", str(out)], "my_results", r"does not hold an earlier demo", out)


def demo_too_few_views(tmp: Path, scene: Path) -> Case:
    out = tmp / "demo"
    return Case(["demo", "--output-dir", str(out), "--views", "3"], "--views", r"--views >= 8", out)


def demo_output_under_a_file(tmp: Path, scene: Path) -> Case:
    blocker = tmp / "results.txt"
    blocker.write_text("x")
    out = blocker / "demo"
    return Case(["demo", "--output-dir", str(out)], "results.txt", r"not a folder", out, extra_watch=[blocker])


def demo_unknown_method(tmp: Path, scene: Path) -> Case:
    out = tmp / "demo"
    return Case(["demo", "--output-dir", str(out), "--method", "tomato-nerf-huge"], "tomato-nerf-huge",
                r"unknown method", out)


TOMATO_NERF_CASES: Dict[str, Builder] = {
    "synth/output-is-a-file": synth_output_is_a_file,
    "synth/output-under-a-file": synth_output_under_a_file,
    "synth/output-holds-a-training-scene": synth_over_a_training_scene,
    "process-data/images-folder-missing": process_images_missing_folder,
    "process-data/images-wrong-file-types": process_images_wrong_file_types,
    "process-data/images-corrupt-photo": process_images_corrupt_photo,
    "process-data/video-not-a-video": process_video_not_a_video,
    "process-data/llff-without-poses": process_llff_without_poses,
    "process-data/output-holds-another-scene": process_output_holds_another_scene,
    "process-data/output-under-a-file": process_output_under_a_file,
    "compare/pred-missing": compare_pred_missing,
    "compare/wrong-file-type": compare_wrong_file_type,
    "compare/empty-cloud": compare_empty_cloud,
    "compare/nan-points": compare_nan_points,
    "compare/output-under-a-file": compare_output_under_a_file,
    "demo/output-holds-other-files": demo_output_holds_other_files,
    "demo/too-few-views": demo_too_few_views,
    "demo/output-under-a-file": demo_output_under_a_file,
    "demo/unknown-method": demo_unknown_method,
}
