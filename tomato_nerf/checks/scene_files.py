"""Checks on a nerfstudio-data scene's files before training: each problem said in one line, with the fix.

nerfstudio's own dataparser meets a bad ``transforms.json`` with an ``AssertionError``, a ``KeyError`` or
a ``FileNotFoundError`` deep in a traceback, sometimes only minutes later in a loader thread (a corrupt
image, a mask of the wrong size), and a NaN in a pose silently trains a NaN model. :func:`validate_scene`
reads the file once and checks, in order:

1. the folder (or ``.json`` file) exists, ``transforms.json`` parses as a JSON object with a non-empty
   ``frames`` list, and ``camera_model`` (if given) is one nerfstudio knows;
2. intrinsics ``fl_x fl_y cx cy w h``, global or per frame, are present, finite numbers, and ``fl_x,
   fl_y, w, h > 0``; distortion coefficients are finite;
3. every ``transform_matrix`` is a 3x4 / 4x4 matrix of finite numbers whose rotation part is a rotation:
   ``max |R^T R - I| < 1e-3`` and ``det R > 0`` (nerfstudio-data poses are rigid: no scale, no mirror),
   with a 4x4's last row ``[0, 0, 0, 1]``;
4. every image file exists and decodes (``PIL.Image.verify``, plus the JPEG end-of-image marker, so a
   truncated file is caught without decoding it), is L/RGB/RGBA and has the size ``w x h`` says;
5. ``mask_path`` is given for every frame or none; each mask exists, decodes, has its image's size and
   one channel (what ``nerfstudio.data.utils.data_utils.get_image_mask_tensor_from_path`` accepts);
6. ``train/val/test_filenames`` (when given) exist for the splits used and name frames of the file;
7. (``check_points``) ``ply_file_path`` is a PLY file with at least one vertex.

Checks on all frames are cheap: PIL reads headers and chunk checksums, it does not decode pixels. Whether the
content can be learned is :mod:`tomato_nerf.checks.scene_content`'s job.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Dict, Iterable, List, Sequence, Union

import numpy as np

from tomato_nerf.errors import InputError

TRANSFORMS_FILE = "transforms.json"
ROTATION_TOLERANCE = 1e-3
"""Largest allowed entry of |R^T R - I| for a camera-to-world rotation."""
INTRINSIC_KEYS = ("fl_x", "fl_y", "cx", "cy", "w", "h")
POSITIVE_KEYS = ("fl_x", "fl_y", "w", "h")
DISTORTION_KEYS = ("k1", "k2", "k3", "k4", "p1", "p2")
IMAGE_MODES = ("L", "RGB", "RGBA")
"""Modes nerfstudio's InputDataset turns into 3 or 4 uint8 channels (L is repeated to RGB)."""
MASK_MODES = ("1", "L", "P", "I", "I;16", "F")
"""Single-channel modes: ``np.array(mask)`` is 2-D, as nerfstudio's mask loader requires."""
_MASK_FIX = "masks must be single-channel 8-bit PNGs (mode L, 255 = plant, 0 = background) the size of their image"

PathLike = Union[str, Path]


def transforms_path(data: PathLike) -> Path:
    """The ``transforms.json`` nerfstudio's dataparser reads for ``--data``: the path itself if it is a .json."""
    data = Path(data)
    return data if data.suffix == ".json" else data / TRANSFORMS_FILE


def validate_scene(
    data_dir: PathLike, splits: Sequence[str] = ("train", "val"), check_files: bool = True, check_points: bool = False
) -> None:
    """Raise :class:`InputError` naming the file and the problem for the first thing wrong with the scene.

    Args:
        data_dir: what ``ns-train --data`` gets: a folder with transforms.json, or the .json file itself.
        splits: the dataparser splits that will be read (training reads train + val, ns-eval test).
        check_files: also open every image and mask (off: only transforms.json itself is checked).
        check_points: also check ``ply_file_path`` (the dataparser reads it when ``load_3D_points`` is on).
    """
    data_dir = Path(data_dir)
    if not data_dir.exists():
        raise InputError(
            "the scene folder does not exist", path=data_dir,
            fix="give --data the folder written by 'tomato-nerf process-data' or 'tomato-nerf synth'",
        )
    if data_dir.is_file() and data_dir.suffix != ".json":
        raise InputError(
            f"is a {data_dir.suffix or 'plain'} file, not a scene folder", path=data_dir,
            fix="give --data the scene folder holding transforms.json (or transforms.json itself)",
        )
    transforms = transforms_path(data_dir)
    root = transforms.parent
    meta = _load_transforms(transforms)
    frames = meta["frames"]
    _check_camera_model(meta, transforms)
    _check_distortion(meta, transforms, "transforms.json")
    has_masks = [("mask_path" in frame) for frame in frames]
    if any(has_masks) and not all(has_masks):
        missing = has_masks.index(False)
        raise InputError(
            f"frame {missing} ({frames[missing].get('file_path')}) has no mask_path while "
            f"{sum(has_masks)} of {len(frames)} frames have one",
            path=transforms, fix="give mask_path for every frame or for none",
        )
    for index, frame in enumerate(frames):
        intrinsics = frame_intrinsics(meta, frame, index, transforms)
        _check_distortion(frame, transforms, f"frame {index}")
        _check_pose(frame, index, transforms)
        if check_files:
            image = _check_image(root / frame["file_path"], intrinsics, transforms)
            if "mask_path" in frame:
                _check_mask(root / str(frame["mask_path"]), image, transforms, index)
    _check_splits(meta, frames, splits, root, transforms)
    if check_points and "ply_file_path" in meta:
        _check_ply(root / str(meta["ply_file_path"]), transforms)


# ---------------------------------------------------------------------------------------------- pieces
def _load_transforms(transforms: Path) -> Dict[str, Any]:
    if not transforms.exists():
        raise InputError(
            f"no {transforms.name} here", path=transforms,
            fix="point --data at a nerfstudio-data folder (made by 'tomato-nerf process-data' or 'ns-process-data')",
        )
    if not transforms.is_file():
        raise InputError("is not a file", path=transforms)
    try:
        text = transforms.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(f"cannot be read ({error})", path=transforms) from error
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as error:
        raise InputError(
            f"is not valid JSON: {error.msg} at line {error.lineno}, column {error.colno}", path=transforms,
            fix="repair the file (it may be truncated) or re-run process-data",
        ) from error
    if not isinstance(meta, dict):
        raise InputError(f"must hold a JSON object, not a {type(meta).__name__}", path=transforms)
    frames = meta.get("frames")
    if not isinstance(frames, list) or not frames:
        raise InputError(
            "has no frames (the 'frames' list is missing or empty)", path=transforms,
            fix="each frame needs a file_path and a transform_matrix",
        )
    for index, frame in enumerate(frames):
        if not isinstance(frame, dict) or not isinstance(frame.get("file_path"), str) or not frame["file_path"]:
            raise InputError(f"frame {index} has no file_path", path=transforms)
    return meta


def _check_camera_model(meta: Dict[str, Any], transforms: Path) -> None:
    if "camera_model" not in meta:
        return
    from nerfstudio.cameras.cameras import CAMERA_MODEL_TO_TYPE

    if meta["camera_model"] not in CAMERA_MODEL_TO_TYPE:
        raise InputError(
            f"unknown camera_model {meta['camera_model']!r}", path=transforms,
            fix=f"use one of {', '.join(CAMERA_MODEL_TO_TYPE)}",
        )


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def frame_intrinsics(meta: Dict[str, Any], frame: Dict[str, Any], index: int, transforms: Path) -> Dict[str, float]:
    """``fl_x fl_y cx cy w h`` of frame ``index`` (its own values over the global ones); InputError when one is
    missing, not a finite number, or (focal lengths, sizes) not positive."""
    values: Dict[str, float] = {}
    for key in INTRINSIC_KEYS:
        value = frame.get(key, meta.get(key))
        where = f"frame {index} ({frame['file_path']})"
        if value is None:
            raise InputError(
                f"{where} has no '{key}' and there is no global '{key}'", path=transforms,
                fix="give the pinhole intrinsics fl_x, fl_y, cx, cy (pixels) and the image size w, h",
            )
        if not _is_number(value) or not math.isfinite(value):
            raise InputError(f"'{key}' of {where} is {value!r}, not a finite number", path=transforms)
        if key in POSITIVE_KEYS and value <= 0:
            raise InputError(
                f"'{key}' of {where} is {value}; it must be > 0", path=transforms,
                fix="focal lengths and image sizes are positive pixel counts; re-run process-data",
            )
        values[key] = float(value)
    return values


def _check_distortion(holder: Dict[str, Any], transforms: Path, where: str) -> None:
    for key in DISTORTION_KEYS:
        if key in holder and (not _is_number(holder[key]) or not math.isfinite(holder[key])):
            raise InputError(f"distortion '{key}' of {where} is {holder[key]!r}, not a finite number", path=transforms)
    if "distortion_params" in holder:
        params = holder["distortion_params"]
        if not isinstance(params, list) or not all(_is_number(v) and math.isfinite(v) for v in params):
            raise InputError(f"distortion_params of {where} must be a list of finite numbers", path=transforms)


def _check_pose(frame: Dict[str, Any], index: int, transforms: Path) -> None:
    where = f"frame {index} ({frame['file_path']})"
    matrix = frame.get("transform_matrix")
    if matrix is None:
        raise InputError(f"{where} has no transform_matrix", path=transforms)
    try:
        pose = np.asarray(matrix, dtype=np.float64)
    except (TypeError, ValueError):
        pose = np.zeros(0)
    if pose.shape not in ((4, 4), (3, 4)):
        raise InputError(
            f"transform_matrix of {where} is not a 4x4 (or 3x4) matrix of numbers", path=transforms,
            fix="transform_matrix is the camera-to-world matrix [[R, t], [0, 0, 0, 1]]",
        )
    if not np.isfinite(pose).all():
        raise InputError(
            f"transform_matrix of {where} contains NaN or infinity", path=transforms,
            fix="drop that frame, or re-run process-data (the pose estimate failed)",
        )
    rotation = pose[:3, :3]
    error = float(np.abs(rotation.T @ rotation - np.eye(3)).max())
    determinant = float(np.linalg.det(rotation))
    if error >= ROTATION_TOLERANCE or determinant <= 0:
        problem = (
            f"mirrors (det R = {determinant:.3g})" if error < ROTATION_TOLERANCE
            else f"is not orthonormal (max |R^T R - I| = {error:.3g}, det R = {determinant:.3g})"
        )
        raise InputError(
            f"transform_matrix of {where} is not a rigid camera pose: its rotation part {problem}", path=transforms,
            fix="poses must be rotations + translations (no scale, shear or mirror); re-orthonormalise R (SVD) or re-run process-data",
        )
    if pose.shape == (4, 4) and not np.allclose(pose[3], [0.0, 0.0, 0.0, 1.0], atol=1e-6):
        raise InputError(f"transform_matrix of {where} has last row {pose[3].tolist()}, not [0, 0, 0, 1]", path=transforms)


def _open_image(path: Path, what: str, transforms: Path):
    """Open, verify (headers + checksums, no pixel decoding) and reopen an image; InputError on any failure."""
    from PIL import Image, UnidentifiedImageError

    if not path.exists():
        raise InputError(
            f"{what} file is missing (listed in {transforms.name})", path=path,
            fix=f"restore the file or remove its frame from {transforms.name}",
        )
    if not path.is_file():
        raise InputError(f"{what} path is not a file", path=path)
    try:
        with Image.open(path) as probe:
            image_format = probe.format
            probe.verify()
        if image_format == "JPEG" and not _jpeg_complete(path):
            raise OSError("the file is truncated (no JPEG end-of-image marker)")
        image = Image.open(path)
    except UnidentifiedImageError as error:
        raise InputError(
            f"{what} is not an image PIL can read (wrong file type or corrupt)", path=path,
            fix="replace it with a PNG or JPEG, or remove its frame",
        ) from error
    except (OSError, SyntaxError, ValueError) as error:  # PIL raises SyntaxError for broken PNG chunks
        raise InputError(f"{what} is corrupt ({error})", path=path, fix="re-export the file, or remove its frame") from error
    return image


def _jpeg_complete(path: Path) -> bool:
    """True when a JPEG ends with the EOI marker FF D9 (trailing zero padding allowed)."""
    with open(path, "rb") as handle:
        handle.seek(0, os.SEEK_END)
        size = handle.tell()
        handle.seek(max(0, size - 1024))
        tail = handle.read().rstrip(b"\x00")
    return tail.endswith(b"\xff\xd9")


def _check_image(path: Path, intrinsics: Dict[str, float], transforms: Path):
    image = _open_image(path, "image", transforms)
    with image:
        size, mode = image.size, image.mode
    if mode not in IMAGE_MODES:
        raise InputError(
            f"image has PIL mode {mode}; nerfstudio reads only {', '.join(IMAGE_MODES)}", path=path,
            fix="convert it to RGB (or RGBA) 8-bit",
        )
    expected = (int(intrinsics["w"]), int(intrinsics["h"]))
    if size != expected:
        raise InputError(
            f"image is {size[0]}x{size[1]} but {transforms.name} says w x h = {expected[0]}x{expected[1]}", path=path,
            fix="resize the image or correct w/h (and the intrinsics) in transforms.json",
        )
    return size


def _check_mask(path: Path, image_size, transforms: Path, index: int) -> None:
    mask = _open_image(path, f"mask of frame {index}", transforms)
    with mask:
        size, mode, bands = mask.size, mask.mode, len(mask.getbands())
    if mode not in MASK_MODES:
        raise InputError(f"mask has {bands} channels (PIL mode {mode}); it must have one", path=path, fix=_MASK_FIX)
    if size != tuple(image_size):
        raise InputError(
            f"mask is {size[0]}x{size[1]} but its image is {image_size[0]}x{image_size[1]}", path=path, fix=_MASK_FIX
        )


def _check_ply(path: Path, transforms: Path) -> None:
    """The sparse point cloud ``ply_file_path`` names: exists, is a PLY with at least one vertex.

    Only the header is read (``element vertex N``): cheap, and it catches the empty and the non-PLY file
    that open3d would silently read as an empty cloud.
    """
    if not path.is_file():
        raise InputError(
            f"point cloud file is missing (ply_file_path in {transforms.name})", path=path,
            fix="restore it, or remove ply_file_path from transforms.json",
        )
    with open(path, "rb") as handle:
        header = handle.read(4096)
    if not header.startswith(b"ply"):
        raise InputError("is not a PLY file (no 'ply' magic line)", path=path, fix="give a .ply point cloud")
    vertices = None
    for line in header.split(b"\n"):
        words = line.split()
        if len(words) == 3 and words[:2] == [b"element", b"vertex"] and words[2].isdigit():
            vertices = int(words[2])
        if line.strip() == b"end_header":
            break
    if not vertices:
        raise InputError(
            "point cloud has no points", path=path,
            fix="re-run process-data (SfM found no points), or remove ply_file_path from transforms.json",
        )


def _normalised(name: str) -> str:
    return os.path.normpath(name)


def _check_splits(
    meta: Dict[str, Any], frames: List[Dict[str, Any]], splits: Iterable[str], root: Path, transforms: Path
) -> None:
    keys = [f"{split}_filenames" for split in ("train", "val", "test")]
    if not any(key in meta for key in keys):
        return
    known = {_normalised(frame["file_path"]) for frame in frames}
    for split in splits:
        key = f"{split}_filenames"
        names = meta.get(key)
        if names is None:
            raise InputError(
                f"lists files for some splits but has no '{key}'", path=transforms,
                fix=f"add '{key}' (a list of frame file_paths) or remove all *_filenames lists",
            )
        if not isinstance(names, list) or not all(isinstance(name, str) for name in names):
            raise InputError(f"'{key}' must be a list of file names", path=transforms)
        unknown = sorted(name for name in names if _normalised(name) not in known)
        if unknown:
            raise InputError(
                f"'{key}' names {len(unknown)} file(s) that are not frames, e.g. {unknown[0]}", path=transforms,
                fix="list only file_paths that appear in 'frames'",
            )
        if split == "train" and not names:
            raise InputError("'train_filenames' is empty: there is nothing to train on", path=transforms)
