"""Every bad input of process-data, through the command: one InputError line naming the file, nothing written.

(Too few registered images and an interrupted run are in test_capture_sfm.py: they need SfM.)
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
from PIL import Image

from tomato_nerf.capture.command import ImagesCommand, LlffCommand, VideoCommand
from tomato_nerf.capture.process import SceneOptions
from tomato_nerf.capture.output_folder import RECORD_NAME
from tomato_nerf.errors import InputError


def _photos(folder: Path, count: int = 3, size=(40, 30)) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    for i in range(count):
        Image.fromarray((rng.random((size[1], size[0], 3)) * 255).astype(np.uint8)).save(folder / f"IMG_{i}.png")
    return folder


def _missing_video(root: Path):
    return VideoCommand(data=root / "none.mp4", output_dir=root / "out"), root / "none.mp4", "video file does not exist"


def _unreadable_video(root: Path):
    junk = root / "junk.mp4"
    junk.write_bytes(b"not a video at all" * 64)
    return VideoCommand(data=junk, output_dir=root / "out"), junk, "cannot be read as a video"


def _no_images(root: Path):
    folder = root / "empty"
    folder.mkdir()
    (folder / "notes.txt").write_text("no pictures")
    return ImagesCommand(data=folder, output_dir=root / "out"), folder, "holds no images"


def _mixed_sizes(root: Path):
    folder = _photos(root / "mixed")
    Image.new("RGB", (41, 30)).save(folder / "IMG_9.png")
    return ImagesCommand(data=folder, output_dir=root / "out"), folder, "images of different sizes: 40x30 (3 images"


def _masks_of_wrong_size(root: Path):
    folder = _photos(root / "photos")
    masks = root / "masks"
    masks.mkdir()
    for i in range(3):
        Image.fromarray(np.full((30, 40 if i else 39), 255, np.uint8)).save(masks / f"IMG_{i}.png")
    command = ImagesCommand(data=folder, output_dir=root / "out", scene=SceneOptions(masks=masks))
    return command, masks / "IMG_0.png", "mask is 39x30 but its image is 40x30"


def _output_holding_another_scene(root: Path):
    output = root / "out"
    output.mkdir()
    (output / RECORD_NAME).write_text(json.dumps({"source": {"kind": "images", "data": "/elsewhere/photos"}}))
    (output / "transforms.json").write_text("{}")
    return ImagesCommand(data=_photos(root / "photos"), output_dir=output), output, "already holds a scene made from /elsewhere"


def _llff_without_poses(root: Path):
    folder = _photos(root / "llff" / "images_8")
    return LlffCommand(data=folder.parent, output_dir=root / "out"), folder.parent / "poses_bounds.npy", "poses_bounds.npy not found"


CASES = {
    "missing video": _missing_video,
    "unreadable video": _unreadable_video,
    "folder with no images": _no_images,
    "mixed image sizes": _mixed_sizes,
    "masks of the wrong size": _masks_of_wrong_size,
    "output holding another scene": _output_holding_another_scene,
    "llff without poses_bounds.npy": _llff_without_poses,
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_is_one_line_naming_the_file_and_writes_nothing(tmp_path: Path, case: str):
    make: Callable = CASES[case]
    command, path, problem = make(tmp_path)
    before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")}
    with pytest.raises(InputError) as raised:
        command.run()
    message = str(raised.value)
    assert message.startswith(f"{path}: ") and problem in message and "\n" not in message, message
    assert not isinstance(raised.value, SystemExit)  # an ordinary exception: `except Exception` catches it
    after = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")}
    assert after == before, "a failed run must leave the file system as it was (no staging folder, no output)"
