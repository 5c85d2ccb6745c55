"""Views in which something between the camera and the plant covers it: their colours on the plant disagree.

A neighbour's leaf that swings in front of the lens for one frame, or a neighbour's branches the camera looks
through, hide the target in that view; the geometry masks cannot see them (they have no SfM points, they stand
outside the target's box, and they cover the target's silhouette with plant colours). What gives them away is
the colour the view sees where the target's surface is:

1. The target hull's voxels (:class:`tomato_nerf.capture.geometry_masks.TargetHull`, at most ``max_voxels`` of
   them) a view sees first along its rays -- within ``depth_slack`` voxels of the nearest one at their pixel -- take
   that view's colour there (RGB of the frame blurred 3 x 3).
2. A voxel seen by at least ``min_views`` views has a consensus colour c_v, the per-channel median over them.
3. View i's agreement a_i is the share of its visible voxels v with

       || Lab(rgb_iv / g_i) - Lab(c_v) || < colour_tolerance,

   g_i being the view's per-channel gain, median_v rgb_iv / c_v (exposure and white-balance drift are not an
   occluder; one covering less than half of the plant does not move the median).
4. View i is occluded when a_i < ``min_ratio`` x median_j a_j.

Occluded views are left out of the scene like blocked ones (:mod:`tomato_nerf.capture.blocked_views`): a mask cannot
hold the plant where the plant is hidden, and training on them puts floaters in front of the camera.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Dict, Sequence

import cv2
import numpy as np
from jaxtyping import Float
from skimage import color

from tomato_nerf.capture.blocked_views import below_median
from tomato_nerf.capture.frames import unit_rgb
from tomato_nerf.capture.sfm_masks import camera_depth, nearest_depth, project_to_pixels
from tomato_nerf.progress import progress_bar


@dataclass(frozen=True)
class OccludedViewOptions:
    """When a view's colours on the target disagree enough with the other views' to call it occluded."""

    min_ratio: float = 0.8
    """A view agreeing with the consensus on less than this share of the capture's median agreement is occluded
    (0: never). Views with a neighbour's leaf or branches in front of the target: 0.66-0.76; every view of the
    sweep's other captures on disk: >= 0.84 (benchmarks/results/notes.md)."""
    colour_tolerance: float = 10.0
    """Delta E (CIE76, after the view's gain) within which a view's colour agrees with the consensus."""
    min_views: int = 4
    """A voxel enters the agreement when at least this many views see it."""
    depth_slack: float = 1.5
    """A voxel is seen by a view when it lies within this many voxel edges of the nearest voxel at its pixel."""
    max_voxels: int = 20000
    """Voxels scored (an even subset of the hull: memory is views x voxels x 3)."""


def view_agreement(
    voxels: Float[np.ndarray, "m 3"], cell: float, images: Dict[str, object], names: Sequence[str],
    load: Callable[[str], np.ndarray], options: OccludedViewOptions = OccludedViewOptions(),
) -> Dict[str, float]:
    """{frame: a_i} (module docstring, steps 1-3) for the frames ``names`` (``images``: their pycolmap images;
    ``load``: name -> frame, read one at a time)."""
    step = max(1, int(np.ceil(len(voxels) / options.max_voxels)))
    points = np.asarray(voxels[::step], dtype=np.float64)
    if len(points) == 0 or len(names) < options.min_views:
        return {}
    colours = np.full((len(names), len(points), 3), np.nan, dtype=np.float32)
    with progress_bar() as progress:
        for index in progress.track(range(len(names)), description="Checking each view's colours on the plant"):
            frame = np.asarray(load(names[index]))[..., :3]
            seen, rows, cols = visible_voxels(images[names[index]], points, frame.shape[:2], options.depth_slack * cell)
            colours[index, seen] = cv2.GaussianBlur(unit_rgb(frame), (3, 3), 0)[rows[seen], cols[seen]]
    counted = np.isfinite(colours[..., 0]).sum(axis=0) >= options.min_views
    colours = colours[:, counted]
    if colours.shape[1] == 0:
        return {}
    consensus = np.nanmedian(colours, axis=0)
    consensus_lab = _lab(consensus)
    agreement: Dict[str, float] = {}
    for index, name in enumerate(names):
        seen = np.isfinite(colours[index, :, 0])
        if not seen.any():
            continue
        gain = np.median(colours[index, seen] / np.maximum(consensus[seen], 1e-3), axis=0)
        corrected = np.clip(colours[index, seen] / np.maximum(gain, 1e-3), 0.0, 1.0)
        distance = np.linalg.norm(_lab(corrected) - consensus_lab[seen], axis=1)
        agreement[name] = float((distance < options.colour_tolerance).mean())
    return agreement


def occluded_views(agreement: Dict[str, float], options: OccludedViewOptions = OccludedViewOptions()) -> Dict[str, float]:
    """{frame: a_i / median a} of the occluded views (module docstring, step 4)."""
    return below_median(agreement, options.min_ratio)


def visible_voxels(image, points: Float[np.ndarray, "m 3"], shape: tuple, slack: float) -> tuple:
    """(seen, rows, cols): which ``points`` the pycolmap ``image`` sees first at their pixel of a frame of ``shape``
    (within ``slack`` of the nearest depth drawn 3 px wide), and where."""
    rows, cols, inside = project_to_pixels(image, points, shape)
    depth = camera_depth(image, points)
    nearest = nearest_depth((rows, cols, inside), depth, shape, 3)
    return inside & (depth <= nearest[rows, cols] + slack), rows, cols


def _lab(rgb: Float[np.ndarray, "m 3"]) -> Float[np.ndarray, "m 3"]:
    return color.rgb2lab(rgb.reshape(-1, 1, 3)).reshape(-1, 3)
