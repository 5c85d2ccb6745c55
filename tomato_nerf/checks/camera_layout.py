"""Where the cameras are and what they look at (issue 16's geometric checks, used by :mod:`.scene_content`).

Pure numpy on the training frames' poses and pinhole intrinsics, OpenGL axes as nerfstudio's ``transform_matrix``
(x right, y up, the camera looks along -z): the span of the camera centres (singular values), duplicate poses,
the largest share of cameras that see one point, and a coarse visual hull of the masks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Sequence, Tuple

import numpy as np

from tomato_nerf.checks.thumbnails import Thumbnail
from tomato_nerf.errors import InputError

POINT_TOLERANCE = 1e-6
"""Centres whose RMS distance from their mean is under this x their largest coordinate are one point (the float
noise of one pose copied to every frame; relative, so a scene in millimetres is no point)."""
LINE_TOLERANCE = 1e-2
"""s2 / s1 below this: the centres deviate from a line by under 1 % of their spread (a slider or a dolly
track): every view of a point lies in the plane through it and the line, so nothing is seen from the side."""
DUPLICATE_TOLERANCE = 1e-4
"""Two frames whose centres are closer than this x the centres' RMS spread and whose rotations differ by
less than this (max |R_i - R_j|) have the same pose: the second adds no viewpoint."""
OVERLAP_DEPTHS = tuple(2.0**k for k in range(-3, 7))
"""Candidate common points: along each camera's axis at these multiples of the centres' RMS spread (an
orbit's centre is at 1x, a forward-facing capture's scene at several x)."""
OVERLAP_CANDIDATE_CAMERAS = 64
"""Candidates are taken along the axes of at most this many cameras (evenly spread): cost ~ cameras x 640."""
MIN_OVERLAP_FRACTION = 0.25
"""Some point must be in view of at least this fraction of the training cameras (an object capture has one
in every view; outward-looking cameras with a 90 degree field of view share a point in ~15 % of views)."""
HULL_RESOLUTION = 32
"""Voxels per side of the coarse visual hull over the cube the cameras look at."""
HULL_MIN_VIEW_FRACTION = 0.5
"""As the data manager's ``hull_min_view_fraction``: voxels seen by fewer cameras are not carved."""
AGREEMENT_RESOLUTION = 64
"""Voxels per side of the hull the masks' agreement is measured with (about a thumbnail pixel each)."""
AGREEMENT_DILATION_PX = 1.0
"""The agreement hull is carved with masks grown by this much (a 1 px leaf or stem of a small thumbnail survives)."""
MIN_MASK_AGREEMENT = 0.9
"""Share of a mask's pixels its other views must confirm (the hull's projection) in the median frame: true masks
are confirmed whole by the hull (1.0 on the suite's 32 px plant and sphere), masks shifted between views by a tenth
of the frame 0.77."""
MAX_NAMED = 5
"""Frames named in one line at most (then "and N more")."""


@dataclass
class Frames:
    """The frames one split reads: their index in transforms.json, poses and pinhole intrinsics."""

    indices: List[int]
    names: List[str]
    c2w: np.ndarray
    """[n, 3, 4] camera-to-world, OpenGL axes (the camera looks along -z)."""
    intrinsics: np.ndarray
    """[n, 4] fx, fy, cx, cy in pixels."""
    sizes: np.ndarray
    """[n, 2] width, height."""

    def __len__(self) -> int:
        return len(self.indices)


# ---------------------------------------------------------------------------------------------- camera centres
def centre_span(centres: np.ndarray) -> Tuple[str, np.ndarray]:
    """("point" | "line" | "plane" | "volume", singular values s1 >= s2 >= s3 of the centred centres [n, 3])."""
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    values = np.linalg.svd(centres - centres.mean(axis=0), compute_uv=False)
    values = np.concatenate([values, np.zeros(3 - len(values))])
    scale = max(float(np.abs(centres).max(initial=0.0)), 1e-12)
    if values[0] / math.sqrt(len(centres)) <= POINT_TOLERANCE * scale:
        return "point", values
    if values[1] < LINE_TOLERANCE * values[0]:
        return "line", values
    if values[2] < LINE_TOLERANCE * values[0]:
        return "plane", values
    return "volume", values


def check_centres(frames: Frames, transforms: Path) -> None:
    """The training cameras' centres span more than a point or a line."""
    kind, values = centre_span(frames.c2w[:, :, 3])
    count = len(frames)
    if kind == "point":
        raise InputError(
            f"all {count} training cameras are at the same position (a camera turning on a tripod, or one pose "
            "copied to every frame): without parallax nothing can be learned about depth",
            path=transforms, fix="capture views from positions around the plant, or re-run process-data",
        )
    if kind == "line":
        raise InputError(
            f"the {count} training camera centres lie on a line (singular values {values[0]:.3g}, {values[1]:.2g}, "
            f"{values[2]:.2g}: the second is under {LINE_TOLERANCE:.0%} of the first); the plant is seen from one "
            "track only", path=transforms, fix="capture views around the plant (an orbit), not along a straight track",
        )


def duplicate_poses(c2w: np.ndarray) -> List[int]:
    """Positions (into ``c2w``) of the frames whose pose equals an earlier frame's (see :data:`DUPLICATE_TOLERANCE`)."""
    centres = c2w[:, :, 3]
    spread = math.sqrt(float(((centres - centres.mean(axis=0)) ** 2).sum(axis=1).mean()))
    close = np.linalg.norm(centres[:, None] - centres[None], axis=-1) <= DUPLICATE_TOLERANCE * spread
    rotations = c2w[:, :, :3].reshape(len(c2w), 9)
    close &= np.abs(rotations[:, None] - rotations[None]).max(axis=-1) <= DUPLICATE_TOLERANCE
    return [j for j in range(len(c2w)) if close[j, :j].any()]


def duplicate_warnings(frames: Frames) -> List[str]:
    duplicates = duplicate_poses(frames.c2w)
    if not duplicates:
        return []
    named = name_frames([frames.indices[j] for j in duplicates], frames.names, frames.indices)
    return [f"{len(duplicates)} of {len(frames)} training frames have the pose of an earlier frame ({named}): "
            "they add no viewpoint"]


# ---------------------------------------------------------------------------------------------- overlap, hull
def seen_by(c2w: np.ndarray, intrinsics: np.ndarray, sizes: np.ndarray, points: np.ndarray) -> np.ndarray:
    """[cameras, points] bool: the point is in front of the camera and projects inside its image (OpenGL axes:
    camera coords p_c = R^T (p - t), depth = -z_c, u = cx + fx x_c / depth, v = cy - fy y_c / depth)."""
    local = np.einsum("nji,nmj->nmi", c2w[:, :, :3], points[None] - c2w[:, None, :, 3])
    depth = -local[..., 2]
    safe = np.where(depth > 0, depth, 1.0)
    u = intrinsics[:, None, 2] + intrinsics[:, None, 0] * local[..., 0] / safe
    v = intrinsics[:, None, 3] - intrinsics[:, None, 1] * local[..., 1] / safe
    width, height = sizes[:, None, 0], sizes[:, None, 1]
    return (depth > 0) & (u >= 0) & (u < width) & (v >= 0) & (v < height)


def common_view(c2w: np.ndarray, intrinsics: np.ndarray, sizes: np.ndarray) -> Tuple[float, np.ndarray]:
    """(largest fraction of the cameras that see one point, that point): candidates along the cameras' axes
    at :data:`OVERLAP_DEPTHS` x the centres' RMS spread."""
    centres = c2w[:, :, 3]
    spread = math.sqrt(float(((centres - centres.mean(axis=0)) ** 2).sum(axis=1).mean()))
    chosen = np.unique(np.linspace(0, len(c2w) - 1, min(len(c2w), OVERLAP_CANDIDATE_CAMERAS)).round().astype(int))
    axes = -c2w[chosen, :, 2]
    depths = spread * np.asarray(OVERLAP_DEPTHS)
    candidates = (centres[chosen, None] + depths[None, :, None] * axes[:, None]).reshape(-1, 3)
    counts = seen_by(c2w, intrinsics, sizes, candidates).sum(axis=0)
    best = int(np.argmax(counts))
    return float(counts[best]) / len(c2w), candidates[best]


def check_overlap(frames: Frames, transforms: Path) -> np.ndarray:
    """Some point is in view of :data:`MIN_OVERLAP_FRACTION` of the training cameras; returns it."""
    fraction, point = common_view(frames.c2w, frames.intrinsics, frames.sizes)
    if fraction >= MIN_OVERLAP_FRACTION:
        return point
    count = len(frames)
    turned = frames.c2w.copy()
    turned[:, :, 1:3] *= -1.0  # OpenCV (looking along +z, y down) read as OpenGL
    turned_fraction, _ = common_view(turned, frames.intrinsics, frames.sizes)
    seen = f"no point in front of the cameras is seen by more than {round(fraction * count)} of the {count} training cameras"
    if turned_fraction >= MIN_OVERLAP_FRACTION:
        raise InputError(
            f"the cameras look away from the region they surround: {seen}, but {round(turned_fraction * count)} "
            "would see one if each looked the other way",
            path=transforms, fix="transform_matrix must be camera-to-world in nerfstudio's OpenGL axes (x right, y up, "
            "looking along -z); poses in OpenCV/COLMAP axes need their 2nd and 3rd columns negated",
        )
    raise InputError(
        f"the views do not overlap: {seen} (at least {MIN_OVERLAP_FRACTION:.0%} must look at a common region)",
        path=transforms, fix="the cameras must look at the plant from around it; check the poses or re-run process-data",
    )


def check_hull(frames: Frames, masks: Dict[int, Thumbnail], point: np.ndarray, transforms: Path) -> None:
    """The masks' coarse visual hull over the cube around ``point`` the cameras look at is not empty, and it
    explains the masks: in most frames (median) at least :data:`MIN_MASK_AGREEMENT` of the mask's pixels lie
    within the hull's projection. Masks that contradict each other across views (shifted, swapped, of another
    capture) carve a hull that only a sliver of each mask agrees with. ``masks``: the (non-empty) pooled masks
    by frame index."""
    import torch  # here, not at the top: the checks run in torch-free commands (tomato-nerf synth) too

    from tomato_nerf.data.plant_box import visual_hull, voxel_centres  # imports torch

    rows = [j for j, index in enumerate(frames.indices) if index in masks]
    thumbnails = [torch.from_numpy(masks[frames.indices[j]].mask) for j in rows]
    factors = [masks[frames.indices[j]].factor for j in rows]
    c2w = frames.c2w[rows]
    half = float(np.median(np.linalg.norm(c2w[:, :, 3] - point, axis=1)))
    aabb = torch.tensor(np.stack([point - half, point + half]), dtype=torch.float32)
    intrinsics = frames.intrinsics[rows] / np.asarray(factors, dtype=np.float64)[:, None]
    occupancy = visual_hull(aabb, HULL_RESOLUTION, torch.tensor(c2w, dtype=torch.float32),
                            torch.tensor(intrinsics, dtype=torch.float32), thumbnails,
                            min_views=min(2, len(rows)), min_view_fraction=HULL_MIN_VIEW_FRACTION)
    fix = ("check that each mask belongs to its image and that transform_matrix is camera-to-world in nerfstudio's "
           "OpenGL axes")
    if not bool(occupancy.any()):
        raise InputError(
            f"the masks do not agree with the cameras: their visual hull is empty (no point lies inside the masks of "
            f"all the cameras that see it, over {len(rows)} training frames)", path=transforms, fix=fix,
        )
    fine = visual_hull(aabb, AGREEMENT_RESOLUTION, torch.tensor(c2w, dtype=torch.float32),
                       torch.tensor(intrinsics, dtype=torch.float32), thumbnails, dilation_px=AGREEMENT_DILATION_PX,
                       min_views=min(2, len(rows)), min_view_fraction=HULL_MIN_VIEW_FRACTION)
    voxels = voxel_centres(aabb, AGREEMENT_RESOLUTION)[fine.reshape(-1)].numpy().astype(np.float64)
    agreement = hull_agreement(c2w, intrinsics, [t.numpy() for t in thumbnails], voxels, 2.0 * half / AGREEMENT_RESOLUTION)
    if np.median(agreement) < MIN_MASK_AGREEMENT:
        worst = [frames.indices[rows[j]] for j in np.argsort(agreement)[:MAX_NAMED]]
        raise InputError(
            f"the masks contradict each other across views: in the median frame only {100 * np.median(agreement):.0f} % "
            f"of the mask lies where the other views' masks put the plant (at least {100 * MIN_MASK_AGREEMENT:.0f} % "
            f"needed; worst: {name_frames(worst, frames.names, frames.indices)})", path=transforms,
            fix=fix + ", or train without masks (remove mask_path)",
        )


def hull_agreement(c2w: np.ndarray, intrinsics: np.ndarray, masks: List[np.ndarray], voxels: np.ndarray, edge: float) -> np.ndarray:
    """Per frame, the share of its mask's pixels within the projection of the hull's ``voxels`` (cubes of side
    ``edge``: centres drawn, then grown by the median voxel's projected half-size; ``intrinsics`` in the masks'
    pixels)."""
    import cv2

    shares = np.ones(len(masks))
    for k, mask in enumerate(masks):
        local = (voxels - c2w[k, :, 3]) @ c2w[k, :, :3]
        depth = -local[:, 2]
        front = depth > 1e-9
        if not front.any() or not mask.any():
            continue
        fx, fy, cx, cy = intrinsics[k]
        cols = np.floor(cx + fx * local[front, 0] / depth[front]).astype(int)
        rows = np.floor(cy - fy * local[front, 1] / depth[front]).astype(int)
        inside = (cols >= 0) & (cols < mask.shape[1]) & (rows >= 0) & (rows < mask.shape[0])
        drawn = np.zeros(mask.shape, dtype=np.uint8)
        drawn[rows[inside], cols[inside]] = 1
        reach = int(np.ceil(np.median(0.5 * fx * edge / depth[front])))
        drawn = cv2.dilate(drawn, np.ones((2 * reach + 1, 2 * reach + 1), np.uint8)) > 0
        shares[k] = float((mask & drawn).sum() / mask.sum())
    return shares


def name_frames(indices: Sequence[int], names: Sequence[str], order: Sequence[int]) -> str:
    """'frame 3 (images/a.png), frame 7 (...) and 4 more', at most :data:`MAX_NAMED` named."""
    where = dict(zip(order, names))
    named = [f"frame {i} ({where[i]})" for i in list(indices)[:MAX_NAMED]]
    more = len(indices) - len(named)
    return ", ".join(named) + (f" and {more} more" if more > 0 else "")
