"""Do a capture's masks hold the plant the cameras orbit? Checks against the SfM model, independent of how the
masks were made.

SfM gives each view its keypoints with a 3-D point behind them. Those points are split by where they lie
(the target region of :mod:`tomato_nerf.capture.target_region`): *target* points (reliable, near the orbit's
axis, above the ground: the plant and its pot) and *background* points (reliable, outside the target box grown
by ``background_margin``, or on / under the ground plane: floor, walls, neighbours). For every view

    recall = |target keypoints inside the mask (grown by ``tolerance_px``)| / |target keypoints|
    leak   = (background keypoints per px inside the mask, shrunk by ``tolerance_px``)
             / (background keypoints per px of the view)

recall says the plant is in the masks; leak says the masks hide what lies behind the plant (true masks well below
1: the floor and wall seen through the leaves keep it above 0), masks on floor patches score about 1 or more. A
view with too few keypoints to decide is not scored. When too few views can be scored on their own (a plant in
front of a textured floor holds few SfM points: SIFT's matches land on the floor), the keypoints of all views are
pooled into one recall and one leak. With too few target keypoints even pooled, the leak is still scored and the
foliage check below stands in for the recall; without that either, the verdict says it could not decide. Target
points stand the region's ``target_height`` above the floor: lower ones are the floor's own noise and leaf edges
matched with the floor behind them.

The keypoints miss what SfM has no points on (shaded, untextured leaves): the checks that need no SfM points, on the
masks' visual hull and the target's foliage, are in :mod:`tomato_nerf.capture.hull_checks`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Tuple

import cv2
import numpy as np
from jaxtyping import Bool

from tomato_nerf.capture.sfm_masks import radial_distance
from tomato_nerf.capture.target_region import TargetRegion


@dataclass(frozen=True)
class MaskCheckOptions:
    """Bounds a mask set must meet against the SfM keypoints (see the module docstring)."""

    min_recall: float = 0.8
    """Mean share of the target's keypoints inside the masks (the plant is in the masks)."""
    min_frame_recall: float = 0.5
    """The same in the worst view (no view misses most of the plant)."""
    max_leak: float = 0.6
    """Mean leak (module docstring): the masks must hide most of what lies behind the plant. (A share form, the
    background's share of the keypoints inside the masks over its share in the view, read about 1 for good masks
    once the target held a few keypoints among hundreds of the floor's.)"""
    max_frame_leak: float = 1.5
    """The worst view's leak (one view's count is noisy)."""
    tolerance_px: int = 2
    """Keypoints are this close to the mask's edge at best (at the frame's resolution)."""
    background_margin: float = 0.1
    """Background points lie outside the target box grown by this fraction of its size."""
    min_keypoints: int = 10
    """A view with fewer target keypoints than this is not scored (too little evidence)."""
    min_views: int = 3
    """Fewer scored views: all views' keypoints are pooled, and with fewer than ``min_views x min_keypoints`` target
    keypoints in all the checks cannot decide (reported, not passed)."""
    max_hull_spill: float = 0.2
    """Most share of the masks' visual hull outside the plant's region (:func:`hull_spill`)."""
    min_foliage_recall: float = 0.9
    """Mean share of the target's foliage pixels (:func:`foliage_recall`) inside the masks: true masks hold nearly
    all of it, masks cut off at half the plant's height by a short box clearly less."""
    min_frame_foliage_recall: float = 0.6
    """The same in the worst scored view."""
    foliage_grow: float = 0.5
    """The target's foliage is carved over the box grown by this times its size on every side (leaves above a box
    that stops short of the plant's top count too)."""
    foliage_resolution: int = 64
    max_foliage_outside: float = 0.5
    """More of the carved foliage than this outside the box's column (its footprint, any height): the plant colours
    are round the target, not on it, and the check cannot decide. A hedge at the horizon is plant-coloured in every
    view at the cameras' height, so a slab through the whole grid survives the carving; leaves reaching past a
    narrow box put only a small share outside."""
    min_foliage_px: int = 20
    """A view with fewer of the target's foliage pixels (mask px) is not scored."""


@dataclass
class MaskCheck:
    name: str
    value: float
    limit: float
    passed: bool
    message: str
    """The summary's sentence: what was measured, the bound, what a miss means."""
    brief: str = ""
    """The numbers alone, for a one-line refusal ("" : the message)."""


@dataclass
class MaskVerdict:
    """The outcome of :func:`check_masks`."""

    checks: List[MaskCheck] = field(default_factory=list)
    per_frame: Dict[str, Dict[str, float]] = field(default_factory=dict)
    decided: bool = True
    """False when the SfM model holds too little of the target to judge the masks."""
    awaits_foliage: bool = False
    """Too few of the target's keypoints to count, but the background's keypoints judged (pooled density leak):
    the verdict decides once the foliage check (:func:`tomato_nerf.capture.hull_checks.foliage_recall`) stands in for the keypoint recall
    (:meth:`add_foliage`)."""
    reason: str = ""
    notes: List[str] = field(default_factory=list)
    """Checks that could not be made (said in the summary, not failed)."""

    @property
    def passed(self) -> bool:
        return self.decided and all(check.passed for check in self.checks)

    def add_foliage(self, check: MaskCheck) -> None:
        """Add the foliage check; it decides a verdict that :attr:`awaits_foliage`."""
        self.checks.append(check)
        if self.awaits_foliage:
            self.decided, self.awaits_foliage = True, False
            self.notes.append(f"the plant's SfM points not counted ({self.reason}): the foliage check stands in")

    def failures(self) -> List[MaskCheck]:
        return [check for check in self.checks if not check.passed]

    def brief(self) -> str:
        """The failing checks' numbers alone (the refusal line), or why the verdict is undecided."""
        if not self.decided:
            return f"not checked ({self.reason})"
        return ", ".join(check.brief or check.message for check in self.failures()) or "passed"

    def summary(self) -> str:
        """One line: passed / failed with the failing numbers / undecided with why."""
        if not self.decided:
            return f"not checked ({self.reason})"
        if self.passed:
            return "passed: " + "; ".join([check.message for check in self.checks] + self.notes)
        return "FAILED: " + "; ".join(check.message for check in self.failures())


@dataclass
class KeypointLabels:
    """Every view's keypoints that have a labelled 3-D point: pixel positions and whether they are the target's."""

    xy: Dict[str, np.ndarray]
    """{frame: (k, 2) keypoint positions, px}"""
    target: Dict[str, np.ndarray]
    """{frame: (k,) bool, True = a target point, False = a background point}"""

    @classmethod
    def from_model(cls, reconstruction: Any, region: TargetRegion, options: MaskCheckOptions) -> "KeypointLabels":
        ids = np.array(list(reconstruction.points3D.keys()), dtype=np.int64)
        points = [reconstruction.points3D[i] for i in ids]
        xyz = np.array([p.xyz for p in points]).reshape(-1, 3)
        errors = np.array([p.error for p in points])
        tracks = np.array([p.track.length() for p in points])
        reliable = (tracks >= 3) & (errors <= 3.0 * np.median(errors)) if len(ids) else np.zeros(0, dtype=bool)
        height = xyz @ region.ground[0] + region.ground[1] if region.ground is not None else np.full(len(xyz), np.inf)
        local = region.to_frame(xyz)
        size = region.box_max - region.box_min
        in_box = np.all((local >= region.box_min) & (local <= region.box_max), axis=1)
        grown = np.all((local >= region.box_min - options.background_margin * size)
                       & (local <= region.box_max + options.background_margin * size), axis=1)
        axis = region.frame[2]
        rho = radial_distance(xyz, region.origin, axis, region.orbit_radius)
        inner = max(0.5 * float(np.max(np.abs(size[:2]))) / region.orbit_radius, 1e-6)
        above = height > max(2.0 * region.clearance, region.target_height)
        target = reliable & in_box & above & (rho < inner)
        background = reliable & (~grown | (height < region.clearance))
        label = {int(i): bool(t) for i, t, b in zip(ids, target, background) if t or b}
        xy: Dict[str, np.ndarray] = {}
        is_target: Dict[str, np.ndarray] = {}
        for image in reconstruction.images.values():
            if not image.has_pose:
                continue
            pairs = [(p.xy, label[p.point3D_id]) for p in image.points2D if p.has_point3D() and p.point3D_id in label]
            xy[image.name] = np.array([p[0] for p in pairs], dtype=np.float64).reshape(-1, 2)
            is_target[image.name] = np.array([p[1] for p in pairs], dtype=bool)
        return cls(xy=xy, target=is_target)


def _lookup(mask: Bool[np.ndarray, "h w"], xy: np.ndarray, scale: float) -> np.ndarray:
    cols = np.clip(np.floor(xy[:, 0] / scale).astype(int), 0, mask.shape[1] - 1)
    rows = np.clip(np.floor(xy[:, 1] / scale).astype(int), 0, mask.shape[0] - 1)
    return mask[rows, cols]


@dataclass
class KeypointCounts:
    """One view's (or pooled views') keypoint counts behind recall and leak (module docstring)."""

    target: int = 0
    target_inside: int = 0
    """Target keypoints inside the mask grown by the tolerance."""
    background: int = 0
    inside: int = 0
    """Keypoints inside the mask shrunk by the tolerance, and of them the background's."""
    background_inside: int = 0
    area_inside: int = 0
    """Pixels of the shrunk mask, and of the view (mask px)."""
    area: int = 0

    def density_leak(self) -> Optional[float]:
        """Background keypoints per px inside the shrunk mask over those per px of the view (module docstring)."""
        if self.area_inside == 0 or self.background == 0:
            return None
        return (self.background_inside / self.area_inside) / (self.background / self.area)

    def __add__(self, other: "KeypointCounts") -> "KeypointCounts":
        return KeypointCounts(*(a + b for a, b in zip(vars(self).values(), vars(other).values())))

    def scores(self, min_keypoints: int) -> Tuple[Optional[float], Optional[float]]:
        """(recall, leak); None where fewer than ``min_keypoints`` keypoints decide it."""
        recall = self.target_inside / self.target if self.target >= min_keypoints else None
        leak = self.density_leak() if self.background >= min_keypoints else None
        return recall, leak


def keypoint_counts(
    mask: Bool[np.ndarray, "h w"], xy: np.ndarray, target: np.ndarray, options: MaskCheckOptions, scale: float = 1.0
) -> KeypointCounts:
    """The counts of one view; ``scale``: frame px per mask px."""
    radius = max(1, int(round(options.tolerance_px / scale)))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    as_u8 = mask.astype(np.uint8)
    grown = cv2.dilate(as_u8, kernel) > 0
    shrunk = cv2.erode(as_u8, kernel) > 0
    inside = _lookup(shrunk, xy, scale) if len(xy) else np.zeros(0, dtype=bool)
    target_inside = int(_lookup(grown, xy[target], scale).sum()) if target.any() else 0
    return KeypointCounts(target=int(target.sum()), target_inside=target_inside, background=int((~target).sum()),
                          inside=int(inside.sum()), background_inside=int((inside & ~target).sum()),
                          area_inside=int(shrunk.sum()), area=int(shrunk.size))


def frame_scores(
    mask: Bool[np.ndarray, "h w"], xy: np.ndarray, target: np.ndarray, options: MaskCheckOptions, scale: float = 1.0
) -> Tuple[Optional[float], Optional[float]]:
    """(recall, leak) of one view (module docstring); None where the view has too few keypoints to say.
    ``scale``: frame px per mask px."""
    return keypoint_counts(mask, xy, target, options, scale).scores(options.min_keypoints)


def check_masks(
    labels: KeypointLabels, masks: Dict[str, Bool[np.ndarray, "h w"]], options: Optional[MaskCheckOptions] = None,
    scale: float = 1.0,
) -> MaskVerdict:
    """The mask set's verdict against the SfM keypoints (``masks``: by frame name; ``scale``: frame px per mask px)."""
    options = options or MaskCheckOptions()
    per_frame: Dict[str, Dict[str, float]] = {}
    recalls, leaks = [], []
    pooled = KeypointCounts()
    for name, mask in masks.items():
        if name not in labels.xy:
            continue
        counts = keypoint_counts(mask, labels.xy[name], labels.target[name], options, scale)
        pooled = pooled + counts
        recall, leak = counts.scores(options.min_keypoints)
        per_frame[name] = {key: value for key, value in (("recall", recall), ("leak", leak)) if value is not None}
        if recall is not None:
            recalls.append((recall, name))
        if leak is not None:
            leaks.append((leak, name))
    if len(recalls) < options.min_views:
        return _pooled_verdict(pooled, len(masks), per_frame, options)
    recall_values = np.array([r for r, _ in recalls])
    leak_values = np.array([v for v, _ in leaks] or [1.0])  # no view with keypoints inside its mask: no better than chance
    worst_recall = min(recalls)
    worst_leak = max(leaks) if leaks else (1.0, "every view")
    checks = [
        MaskCheck("target_recall", float(recall_values.mean()), options.min_recall,
                  recall_values.mean() >= options.min_recall and worst_recall[0] >= options.min_frame_recall,
                  f"the masks hold {100 * recall_values.mean():.0f} % of the plant's SfM points (worst view "
                  f"{100 * worst_recall[0]:.0f} %, {worst_recall[1]}; at least {100 * options.min_recall:.0f} % / "
                  f"{100 * options.min_frame_recall:.0f} % needed)",
                  f"plant's SfM points in the masks {100 * recall_values.mean():.0f} % (worst "
                  f"{100 * worst_recall[0]:.0f} %; {100 * options.min_recall:.0f} / {100 * options.min_frame_recall:.0f} % needed)"),
        MaskCheck("background_leak", float(leak_values.mean()), options.max_leak,
                  leak_values.mean() <= options.max_leak and worst_leak[0] <= options.max_frame_leak,
                  f"floor, walls and neighbours show through the masks at {leak_values.mean():.2f} x their density "
                  f"in the views (worst view {worst_leak[0]:.2f}, {worst_leak[1]}; at most {options.max_leak:.2f} / "
                  f"{options.max_frame_leak:.2f})",
                  f"background through the masks {leak_values.mean():.2f} x (worst {worst_leak[0]:.2f}; at most "
                  f"{options.max_leak:.2f} / {options.max_frame_leak:.2f})"),
    ]
    return MaskVerdict(checks=checks, per_frame=per_frame)


def _pooled_verdict(
    pooled: KeypointCounts, views: int, per_frame: Dict[str, Dict[str, float]], options: MaskCheckOptions
) -> MaskVerdict:
    """Recall and density leak over all views' keypoints together (no view is judged on its own). With too few
    target keypoints even pooled, the density leak alone, and the verdict waits for the foliage check."""
    needed = options.min_views * options.min_keypoints
    recall, _ = pooled.scores(needed)
    leak = pooled.density_leak()
    leak_check = MaskCheck("background_leak", 1.0 if leak is None else leak, options.max_leak,
                           leak is not None and leak <= options.max_leak,
                           f"floor, walls and neighbours show through the masks at "
                           f"{'–' if leak is None else format(leak, '.2f')} x their density in the views "
                           f"(pooled; at most {options.max_leak:.2f})",
                           f"background through the masks {'–' if leak is None else format(leak, '.2f')} x (pooled; at "
                           f"most {options.max_leak:.2f})")
    if recall is None:
        reason = f"{pooled.target} SfM keypoints of the target in all {views} views, {needed} needed"
        if pooled.background < needed:  # nothing to say that the masks hide the floor
            return MaskVerdict(per_frame=per_frame, decided=False, reason=reason)
        return MaskVerdict(checks=[leak_check], per_frame=per_frame, decided=False, awaits_foliage=True, reason=reason)
    where = f"pooled over {views} views: {pooled.target} keypoints of the target"
    checks = [
        MaskCheck("target_recall", recall, options.min_recall, recall >= options.min_recall,
                  f"the masks hold {100 * recall:.0f} % of the plant's SfM points ({where}; at least "
                  f"{100 * options.min_recall:.0f} % needed)",
                  f"plant's SfM points in the masks {100 * recall:.0f} % (pooled; {100 * options.min_recall:.0f} % needed)"),
        leak_check,
    ]
    return MaskVerdict(checks=checks, per_frame=per_frame)
