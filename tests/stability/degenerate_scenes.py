"""Well-formed scenes whose content cannot be learned (issue 16), made from the good tiny plant scene.

Each breaker edits a copy of the 16-view, 32 px scene (train: frames 1-7 and 9-15, val/test: 0 and 8) and
returns what the one-line error (or, for the partial cases, the warning) must name and say (a regex).
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path
from typing import Callable, Dict, Tuple

import numpy as np
from PIL import Image

from tests.stability.bad_inputs import edit_transforms

Breaker = Callable[[Path], Tuple[str, str]]
TRAIN = 14
LOG_COLUMNS = re.compile(r"^(\[\d\d:\d\d:\d\d\]| {11})|\s+\S+\.py:\d+\s*$")


def logged(stdout: str) -> str:
    """rich's log lines as one string: the time and file:line columns dropped, wrapped lines joined."""
    return " ".join(" ".join(LOG_COLUMNS.sub("", line).split()) for line in stdout.splitlines())


def copy_whole_scene(scene: Path, tmp: Path, name: str = "scene") -> Path:
    """A copy that can also train (depth included)."""
    target = tmp / name
    shutil.copytree(scene, target, ignore=shutil.ignore_patterns("gt_points.ply", "preview.png"))
    return target


def _frames(scene: Path) -> list:
    return json.loads((scene / "transforms.json").read_text())["frames"]


def _rewrite(scene: Path, key: str, make: Callable[[int, Image.Image], Image.Image], only=None) -> None:
    for index, frame in enumerate(_frames(scene)):
        if only is None or index in only:
            path = scene / frame[key]
            with Image.open(path) as image:
                replaced = make(index, image.copy())
            replaced.save(path)


def _edit_poses(scene: Path, edit: Callable[[int, np.ndarray], np.ndarray]) -> None:
    def apply(meta):
        for index, frame in enumerate(meta["frames"]):
            frame["transform_matrix"] = edit(index, np.array(frame["transform_matrix"])).tolist()

    edit_transforms(scene, apply)


# ------------------------------------------------------------------------------------------- fatal
def single_frame(scene: Path):
    def edit(meta):
        meta["frames"] = meta["frames"][:1]
        for key in ("train_filenames", "val_filenames", "test_filenames"):
            meta.pop(key)

    edit_transforms(scene, edit)
    return "transforms.json", r"1 frame: nerfstudio's split \(train_split_fraction 0\.9\) gives 1 training and 0 eval"


def same_pose(scene: Path):
    first = np.array(_frames(scene)[0]["transform_matrix"])
    _edit_poses(scene, lambda index, pose: first)
    return "transforms.json", rf"all {TRAIN} training cameras are at the same position"


def masks_all_background(scene: Path):
    _rewrite(scene, "mask_path", lambda index, mask: Image.new("L", mask.size, 0))
    return "transforms.json", rf"masks are empty \(no plant pixel\) on {TRAIN} of {TRAIN} training frames"


def masks_all_plant(scene: Path):
    _rewrite(scene, "mask_path", lambda index, mask: Image.new("L", mask.size, 255))
    return "transforms.json", rf"masks are all plant \(no background\) on {TRAIN} of {TRAIN} training frames"


def too_few_training_views(scene: Path):
    def edit(meta):
        meta["train_filenames"] = meta["train_filenames"][:2]

    edit_transforms(scene, edit)
    return "transforms.json", r"give 2 training and 2 eval frames; training needs at least 3 training frames"


def centres_on_a_line(scene: Path):
    def onto_line(index, pose):
        pose[:3, 3] = np.array([1.0, 0.0, 0.5]) + 0.05 * index * np.array([0.0, 1.0, 0.0])
        return pose

    _edit_poses(scene, onto_line)
    return "transforms.json", r"training camera centres lie on a line"


def cameras_look_away(scene: Path):
    """OpenCV axes (looking along +z) written as if they were OpenGL: every camera faces outward."""

    def flip(index, pose):
        pose[:3, 1:3] *= -1.0
        return pose

    _edit_poses(scene, flip)
    return "transforms.json", r"the cameras look away from the region they surround"


def views_do_not_overlap(scene: Path):
    """Each camera turned to look along the orbit (a car on a roundabout), level: neighbours share a little of
    their view, no point is seen by many; turned around they look along the orbit the other way."""
    centres = np.array([np.array(frame["transform_matrix"])[:3, 3] for frame in _frames(scene)])
    middle = centres.mean(axis=0)

    def along_the_orbit(index, pose):
        outward = (centres[index] - middle) * np.array([1.0, 1.0, 0.0])
        back = -np.cross([0.0, 0.0, 1.0], outward / np.linalg.norm(outward))  # the camera looks along -z
        right = np.cross([0.0, 0.0, 1.0], back)
        pose[:3, :3] = np.stack([right, np.cross(back, right), back], axis=1)
        return pose

    _edit_poses(scene, along_the_orbit)
    return "transforms.json", r"the views do not overlap: no point in front of the cameras is seen by more than 3 of the 14"


def images_one_colour(scene: Path):
    _rewrite(scene, "file_path", lambda index, image: Image.new(image.mode, image.size, (90, 120, 60)))
    return "transforms.json", rf"images are one colour \(no texture\) on {TRAIN} of {TRAIN} training frames"


def masks_from_another_scene(scene: Path):
    """Each mask a small blob at a random place: well-formed, non-empty, but no 3-D shape agrees with them."""
    rng = np.random.default_rng(1)

    def blob(index, mask):
        array = np.zeros((mask.size[1], mask.size[0]), dtype=np.uint8)
        row, col = rng.integers(0, mask.size[1] - 3), rng.integers(0, mask.size[0] - 3)
        array[row : row + 3, col : col + 3] = 255
        return Image.fromarray(array, "L")

    _rewrite(scene, "mask_path", blob)
    return "transforms.json", r"the masks do not agree with the cameras: their visual hull is empty"


FATAL: Dict[str, Breaker] = {
    "single-frame": single_frame,
    "same-pose": same_pose,
    "masks-all-background": masks_all_background,
    "masks-all-plant": masks_all_plant,
    "too-few-training-views": too_few_training_views,
    "centres-on-a-line": centres_on_a_line,
    "cameras-look-away": cameras_look_away,
    "views-do-not-overlap": views_do_not_overlap,
    "images-one-colour": images_one_colour,
    "masks-from-another-scene": masks_from_another_scene,
}
"""The issue's table (the first three) and seven more of the family."""


# ------------------------------------------------------------------------------------------- partial
def a_few_empty_masks(scene: Path):
    _rewrite(scene, "mask_path", lambda index, mask: Image.new("L", mask.size, 0), only={3, 5})
    return "frame_00005.png", r"masks are empty \(no plant pixel\) on 2 frames: frame 3 \(images/frame_00003\.png\)"


def a_few_duplicate_poses(scene: Path):
    """Frames 4 and 6 replaced by copies of frame 2 (image, mask and pose): a pause in a tripod-free capture."""
    frames = _frames(scene)
    for index in (4, 6):
        for key in ("file_path", "mask_path"):
            shutil.copy(scene / frames[2][key], scene / frames[index][key])
    pose = np.array(frames[2]["transform_matrix"])
    _edit_poses(scene, lambda index, current: pose if index in (4, 6) else current)
    return "frame_00006.png", r"2 of 14 training frames have the pose of an earlier frame \(frame 4 \(images/frame_00004\.png\)"


def a_few_constant_images(scene: Path):
    _rewrite(scene, "file_path", lambda index, image: Image.new(image.mode, image.size, (0, 0, 0)), only={3, 9})
    return "frame_00009.png", r"images are one colour \(no texture\) on 2 frames: frame 3"


PARTIAL: Dict[str, Breaker] = {
    "a-few-empty-masks": a_few_empty_masks,
    "a-few-duplicate-poses": a_few_duplicate_poses,
    "a-few-constant-images": a_few_constant_images,
}
