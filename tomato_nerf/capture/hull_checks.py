"""Do a capture's masks describe one object, the plant the cameras orbit? Checks on visual hulls, no SfM points needed.

- :func:`multiview_consistency`: each mask against the silhouette of all masks' robust visual hull (a view's own
  neighbour, floor patch or shifted outline is not on it);
- :func:`hull_spill`: how much of that hull lies outside the target box (masks holding floor or sky in every view);
- :func:`foliage_recall`: the target's foliage -- the plant-coloured pixels (:func:`tomato_nerf.capture.masks.plant_mask`)
  that all views agree lie in one place round the box (:func:`carve_foliage`; a neighbour or hedge of plant colour
  is elsewhere in each view and carved away) -- must be inside the masks,

      foliage recall = |target foliage px inside the mask (grown by 1 px)| / |target foliage px|

  True masks score close to 1. Masks of the pot and the fruit alone, the leaves between them lost, score far lower,
  even where the keypoint checks (:mod:`tomato_nerf.capture.mask_checks`) all pass; so do masks whose box stopped
  short of the plant's top.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, Optional, Tuple

import cv2
import numpy as np
from jaxtyping import Bool, Float
from scipy import ndimage

from tomato_nerf.capture.mask_checks import MaskCheckOptions
from tomato_nerf.capture.sfm_masks import mask_votes
from tomato_nerf.capture.target_region import TargetRegion

CONSISTENCY_FOOTPRINT_PX = 2.0
"""Voxel size of :func:`multiview_consistency`, in mask pixels at the orbit's axis, so the score does not depend
on the box's size (a fixed voxel count per side does). Coarser voxels lower the score of true masks towards that of
masks misaligned between views."""


def multiview_consistency(
    reconstruction: Any,
    masks: Dict[str, Bool[np.ndarray, "h w"]],
    region: TargetRegion,
    footprint_px: float = CONSISTENCY_FOOTPRINT_PX,
    agree: float = 0.9,
    scale: float = 1.0,
) -> Dict[str, Tuple[float, float]]:
    """Per frame, (IoU of its mask with the silhouette of the masks' robust visual hull, share of the mask's pixels
    the silhouette explains: all but those farther than 1 px from it in parts at least 3 px wide -- slivers thinner
    than that are leaf edges and petioles too thin for the voxels, a neighbour or a shifted outline is wider).

    ``scale``: frame px per mask px (masks may be downscaled copies).

    The region's box is cut into voxels ``footprint_px`` mask pixels wide where the cameras see the axis
    (edge = footprint_px x scale x r / f, r the orbit radius, f the focal length in frame px; at most 128 per
    axis). A voxel is kept when it projects inside the masks of at least ``agree`` of the views that see it; the
    kept voxels are projected back into each frame (closed by 3 px). 1 = the masks describe one 3-D object; a
    frame whose mask holds something the others do not see there (a neighbour, a patch of floor, a shifted
    outline) scores lower on both.
    """
    focal = next(image.camera for image in reconstruction.images.values() if image.has_pose).mean_focal_length()
    _, world = region.voxel_grid(footprint_px * scale * region.orbit_radius / focal)
    inside, seen, pixels = mask_votes(reconstruction, masks, world, scale)
    kept = (seen >= 3) & (inside >= agree * seen)
    scores = {}
    kernel = np.ones((3, 3), np.uint8)
    for name, (rows, cols, visible) in pixels.items():
        mask = masks[name]
        hull = np.zeros(mask.shape, dtype=np.uint8)
        hull[rows[visible & kept], cols[visible & kept]] = 1
        hull = cv2.morphologyEx(hull, cv2.MORPH_CLOSE, kernel)
        unexplained = (mask & (cv2.dilate(hull, kernel) == 0)).astype(np.uint8)
        unexplained = cv2.morphologyEx(unexplained, cv2.MORPH_OPEN, kernel) > 0
        hull = hull > 0
        union, area = (hull | mask).sum(), mask.sum()
        scores[name] = (1.0 if union == 0 else float((hull & mask).sum() / union),
                        1.0 if area == 0 else 1.0 - float(unexplained.sum() / area))
    return scores


def hull_spill(
    reconstruction: Any, masks: Dict[str, Bool[np.ndarray, "h w"]], region: TargetRegion, grow: float = 1.0,
    resolution: int = 64, agree: float = 0.9, scale: float = 1.0,
) -> float:
    """Share of the masks' robust visual hull that lies outside the target box.

    The hull is carved over the box grown by ``grow`` times its size on every side: a voxel is kept when it
    projects inside the masks of at least ``agree`` of the (>= 3) views that see it. Masks of the plant alone
    carve a hull inside the box (share ~0); masks that also hold the floor, a wall or the sky in every view keep
    the empty space in front of them too (share well above 0), however consistent they are across views.
    Voxels under the ground plane are left out (the pot's silhouette cone goes on below the floor).
    ``scale``: frame px per mask px.
    """
    local, world = region.voxel_centres(resolution, grow)
    inside, seen, _ = mask_votes(reconstruction, masks, world, scale)
    kept = (seen >= 3) & (inside >= agree * seen)
    if region.ground is not None:  # nothing under the floor is seen: the silhouettes' cones go on below it
        kept &= world @ region.ground[0] + region.ground[1] > 0.0
    if not kept.any():
        return 0.0
    in_box = np.all((local >= region.box_min) & (local <= region.box_max), axis=1)
    return float((kept & ~in_box).sum() / kept.sum())



@dataclass
class TargetFoliage:
    """The target's foliage carved in 3-D (:func:`carve_foliage`)."""

    local: Float[np.ndarray, "m 3"]
    """Orbit-frame centres of the kept voxels."""
    world: Float[np.ndarray, "m 3"]
    pixels: Dict[str, tuple]
    """Per view, (rows, cols, visible) of every voxel of the grid (:func:`tomato_nerf.capture.sfm_masks.mask_votes`)."""
    kept: Bool[np.ndarray, "n"]
    """Which voxels of the grid are the target's foliage."""


def carve_foliage(
    reconstruction: Any, foliage: Dict[str, Bool[np.ndarray, "h w"]], region: TargetRegion, options: MaskCheckOptions,
    scale: float = 1.0,
) -> Tuple[Optional[TargetFoliage], str]:
    """(the target's foliage, "") or (None, why there is none to judge by).

    Voxels of the box grown by ``options.foliage_grow`` that project into the plant-coloured pixels (``foliage``) of
    at least 0.9 of the >= 3 views that see them, above the ground, in 26-connected parts that reach into the box
    (a neighbour of plant colour is elsewhere in each view and carved; one standing inside the grid is a part of
    its own). More than ``options.max_foliage_outside`` of them outside the box's column: plant colours round the
    target (a hedge), nothing to judge by. ``scale``: frame px per mask px."""
    n = options.foliage_resolution
    local, world = region.voxel_centres(n, options.foliage_grow)
    inside, seen, pixels = mask_votes(reconstruction, foliage, world, scale)
    kept = (seen >= 3) & (inside >= 0.9 * seen)
    if region.ground is not None:
        kept &= world @ region.ground[0] + region.ground[1] > region.clearance
    in_box = np.all((local >= region.box_min) & (local <= region.box_max), axis=1)
    parts, _ = ndimage.label(kept.reshape(n, n, n), structure=np.ones((3, 3, 3), dtype=bool))
    parts = parts.ravel()
    touching = np.unique(parts[kept & in_box])
    kept &= np.isin(parts, touching[touching > 0])
    if not kept.any():
        return None, "no plant-coloured voxels agreed on by the views"
    column = np.all((local[:, :2] >= region.box_min[:2]) & (local[:, :2] <= region.box_max[:2]), axis=1)
    outside = float((kept & ~column).sum() / kept.sum())
    if outside > options.max_foliage_outside:
        return None, f"{100 * outside:.0f} % of the plant colours all views agree on lie round the target, not on it"
    return TargetFoliage(local=local[kept], world=world[kept], pixels=pixels, kept=kept), ""


def foliage_recall(
    reconstruction: Any, masks: Dict[str, Bool[np.ndarray, "h w"]], foliage: Dict[str, Bool[np.ndarray, "h w"]],
    region: TargetRegion, options: MaskCheckOptions, scale: float = 1.0,
) -> Tuple[Dict[str, float], str]:
    """({frame: share of the target's foliage pixels inside its mask}, "" or why none could be scored).

    The target's foliage (:func:`carve_foliage`) projected back into each view and met with its plant-coloured
    pixels; a view with fewer than ``options.min_foliage_px`` of them is not scored. ``scale``: frame px per mask px."""
    carved, why = carve_foliage(reconstruction, foliage, region, options, scale)
    if carved is None:
        return {}, why
    recalls: Dict[str, float] = {}
    kernel = np.ones((3, 3), np.uint8)
    for name, (rows, cols, visible) in carved.pixels.items():
        if name not in masks:  # a view left out of the scene has no mask
            continue
        drawn = np.zeros(foliage[name].shape, dtype=np.uint8)
        drawn[rows[visible & carved.kept], cols[visible & carved.kept]] = 1
        target = (cv2.morphologyEx(drawn, cv2.MORPH_CLOSE, kernel) > 0) & foliage[name]
        if target.sum() < options.min_foliage_px:
            continue
        grown = cv2.dilate(masks[name].astype(np.uint8), kernel) > 0
        recalls[name] = float((target & grown).sum() / target.sum())
    return recalls, "" if recalls else "too few foliage pixels in every view"
