"""Checks on what a well-formed scene holds: can it be learned at all? (issue 16)

:mod:`.scene_files` checks the files; these checks look at their content, on the frames the run
reads (nerfstudio's train and val splits), before anything is written. Each fatal problem is an
:class:`InputError` (one line: the file or frames, what is wrong, what to do); a partial one (a few empty
masks, duplicate poses, constant images) is returned as a warning naming the frames, and the run goes on.
In order:

1. enough frames for the split: at least :data:`MIN_TRAIN_FRAMES` training frames (nerfstudio's dataparser
   divides by the cameras' spread, so one frame is a ZeroDivisionError); no eval frame only warns;
2. (:mod:`.camera_layout`) camera centres spanning a region: the singular values s1 >= s2 >= s3 of the centred training camera
   centres, relative to the largest (nerfstudio scales the scene by the centres' spread, so s1 *is* the
   scene scale): s1 ~ 0 is a point (a tripod), s2 / s1 < :data:`LINE_TOLERANCE` a line;
3. (:mod:`.thumbnails`) images not constant (a thumbnail's range of values), masks neither empty nor full, on (nearly) every frame;
4. views that overlap: some point in front of the cameras is seen by :data:`MIN_OVERLAP_FRACTION` of them;
   when none is but would be with each camera turned around, the poses look away from what they surround;
5. masks consistent with the cameras: the masks' visual hull (coarse, from thumbnails) is not empty.

Cheap by design: images are read as thumbnails (a JPEG is decoded at reduced size), masks once each,
the geometry is a few numpy products over cameras x candidate points.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from tomato_nerf.checks.camera_layout import Frames, check_centres, check_hull, check_overlap, duplicate_warnings, name_frames
from tomato_nerf.checks.scene_files import frame_intrinsics, transforms_path
from tomato_nerf.checks.thumbnails import Thumbnail, read_thumbnails
from tomato_nerf.errors import InputError

MIN_TRAIN_FRAMES = 3
"""Fewest training frames: three is the fewest whose centres span a plane (two always lie on a line, and the
visual hull of two silhouettes is the intersection of two cones)."""
MIN_EVAL_FRAMES = 1
"""Fewer eval frames only warn: nerfstudio trains without any (measured: 9 frames, 0 eval, steps-per-eval 1,
exit 0), but then its eval metrics and ns-eval have nothing to measure."""
EMPTY_MASK_COVERAGE = 1e-4
"""A mask with fewer plant pixels than this fraction is empty (at 1600 x 1200 px: under 192 px, a speck)."""
FULL_MASK_COVERAGE = 1.0 - 1e-4
"""A mask with more plant pixels than this fraction is all plant (no background left to learn)."""
DEGENERATE_FRACTION = 0.9
"""Problems on at least this fraction of the training frames are fatal ("nearly every frame"); fewer warn."""

PathLike = Union[str, Path]


# ---------------------------------------------------------------------------------------------- entry point
def check_scene_content(data: PathLike, dataparser: Any = None) -> List[str]:
    """Raise :class:`InputError` for a scene that cannot be learned; return warnings (partial problems).

    Args:
        data: the scene folder (or its transforms.json), already passed by :func:`validate_scene`.
        dataparser: nerfstudio's ``NerfstudioDataParserConfig`` of the run (its split settings); None = defaults.
    """
    transforms = transforms_path(data)
    root = transforms.parent
    meta = json.loads(transforms.read_text(encoding="utf-8"))
    all_frames = meta["frames"]

    def frames_of(indices: Sequence[int]) -> Frames:
        intrinsics = [frame_intrinsics(meta, all_frames[i], i, transforms) for i in indices]
        return Frames(
            indices=list(indices),
            names=[all_frames[i]["file_path"] for i in indices],
            c2w=np.array([np.asarray(all_frames[i]["transform_matrix"], dtype=np.float64)[:3, :4] for i in indices]),
            intrinsics=np.array([[k["fl_x"], k["fl_y"], k["cx"], k["cy"]] for k in intrinsics]).reshape(-1, 4),
            sizes=np.array([[k["w"], k["h"]] for k in intrinsics]).reshape(-1, 2),
        )

    train_indices, eval_indices = split_indices(meta, dataparser)
    warnings = check_frame_counts(len(all_frames), len(train_indices), len(eval_indices), meta, dataparser, transforms)
    train = frames_of(train_indices)
    check_centres(train, transforms)
    warnings += duplicate_warnings(train)

    read = sorted(set(train_indices) | set(eval_indices))
    has_masks = "mask_path" in all_frames[0]
    thumbnails = read_thumbnails(root, [all_frames[i] for i in read], has_masks)
    by_index = dict(zip(read, thumbnails))
    constant = [i for i in read if by_index[i].constant]
    warnings += _degenerate(constant, train_indices, all_frames, transforms, "images are one colour (no texture)",
                            "check the image folder (a lens cap, a blank export) and drop those frames")
    masks: Dict[int, Thumbnail] = {}
    if has_masks:
        empty = [i for i in read if by_index[i].coverage < EMPTY_MASK_COVERAGE]
        full = [i for i in read if by_index[i].coverage > FULL_MASK_COVERAGE]
        fix = "masks must be 255 on the plant and 0 on the background: check that they belong to these images"
        warnings += _degenerate(empty, train_indices, all_frames, transforms, "masks are empty (no plant pixel)", fix,
                                others=full)
        warnings += _degenerate(full, train_indices, all_frames, transforms, "masks are all plant (no background)", fix,
                                others=empty)
        masks = {i: by_index[i] for i in train_indices if by_index[i].coverage >= EMPTY_MASK_COVERAGE}
    point = check_overlap(train, transforms)
    if masks:
        check_hull(train, masks, point, transforms)
    return warnings


# ---------------------------------------------------------------------------------------------- frame counts
def split_indices(meta: Dict[str, Any], dataparser: Any = None) -> Tuple[List[int], List[int]]:
    """Indices (into ``meta["frames"]``) of nerfstudio's train and val splits, as its dataparser chooses them:
    the ``*_filenames`` lists when given, else its eval_mode on the frames sorted by file name."""
    names = [os.path.normpath(frame["file_path"]) for frame in meta["frames"]]
    if "train_filenames" in meta:
        listed = [{os.path.normpath(n) for n in meta.get(f"{key}_filenames", [])} for key in ("train", "val")]
        train, val = ([i for i, name in enumerate(names) if name in chosen] for chosen in listed)
        return train, val
    order = sorted(range(len(names)), key=lambda i: names[i])
    i_train, i_eval = _split([names[i] for i in order], dataparser)
    return [order[i] for i in i_train], [order[i] for i in i_eval]


def _split(names: List[str], dataparser: Any) -> Tuple[Sequence[int], Sequence[int]]:
    from nerfstudio.data.utils import dataparsers_utils as split

    mode = getattr(dataparser, "eval_mode", "fraction")
    if mode == "filename":
        return split.get_train_eval_split_filename(names)
    if mode == "interval":
        return split.get_train_eval_split_interval(names, getattr(dataparser, "eval_interval", 8))
    if mode == "all":
        return split.get_train_eval_split_all(names)
    return split.get_train_eval_split_fraction(names, float(getattr(dataparser, "train_split_fraction", 0.9)))


def _fewest_frames(dataparser: Any, eval_too: bool) -> Optional[int]:
    """The fewest frames whose split has enough training (and ``eval_too``: eval) frames; None for the filename
    split, which depends on the names."""
    if getattr(dataparser, "eval_mode", "fraction") == "filename":
        return None
    for count in range(1, 10_000):
        i_train, i_eval = _split([str(i) for i in range(count)], dataparser)
        if len(i_train) >= MIN_TRAIN_FRAMES and (len(i_eval) >= MIN_EVAL_FRAMES or not eval_too):
            return count
    return None


def check_frame_counts(
    total: int, num_train: int, num_eval: int, meta: Dict[str, Any], dataparser: Any, transforms: Path
) -> List[str]:
    """Enough training frames for the split (an ``InputError`` saying how many there are and are needed); no eval
    frame is a warning (returned)."""
    if "train_filenames" in meta:
        split, fix = "train_filenames / val_filenames give", "list more frames in train_filenames / val_filenames"
    else:
        mode = getattr(dataparser, "eval_mode", "fraction")
        how = f"train_split_fraction {getattr(dataparser, 'train_split_fraction', 0.9):g}" if mode == "fraction" else f"eval_mode {mode}"
        split = f"{total} frame{'s' if total != 1 else ''}: nerfstudio's split ({how}) gives"
        enough = _fewest_frames(dataparser, eval_too=num_train >= MIN_TRAIN_FRAMES)
        fix = f"capture at least {enough} frames" if enough else "capture more frames"
        fix += ", or list train_filenames and val_filenames in transforms.json"
    counts = f"{split} {num_train} training and {num_eval} eval frames"
    if num_train < MIN_TRAIN_FRAMES:
        raise InputError(f"{counts}; training needs at least {MIN_TRAIN_FRAMES} training frames", path=transforms, fix=fix)
    if num_eval < MIN_EVAL_FRAMES:
        return [f"{counts}: training goes on, but the eval metrics and ns-eval have nothing to measure ({fix})"]
    return []


# ---------------------------------------------------------------------------------------------- images, masks
def _degenerate(
    bad: List[int], train: Sequence[int], frames: List[Dict[str, Any]], transforms: Path, what: str, fix: str,
    others: Sequence[int] = (),
) -> List[str]:
    """Fatal when ``bad`` (with ``others``, the other kind of bad) covers nearly every training frame, else a warning."""
    if not bad:
        return []
    train_set = set(train)
    bad_train = [i for i in bad if i in train_set]
    unusable = len(set(bad_train) | (set(others) & train_set))
    order = list(range(len(frames)))
    names = [frame["file_path"] for frame in frames]
    if bad_train and unusable >= DEGENERATE_FRACTION * len(train):
        raise InputError(
            f"{what} on {len(bad_train)} of {len(train)} training frames: {name_frames(bad_train, names, order)}",
            path=transforms, fix=fix,
        )
    named = name_frames(bad, names, order)
    return [f"{what} on {len(bad)} frame{'s' if len(bad) != 1 else ''}: {named}; training goes on"]
