"""Is this reconstruction the capture the user made? Cheap geometric sanity checks of SfM poses.

SfM can return a wrong model with a good reprojection error: on repetitive textures (tiles, glass panes,
rows of identical plants) the matcher links the wrong views and the mapper builds a self-consistent but
false scene, e.g. camera centres on a line while the views turn through 360 deg (issue 13). A capture of one
plant has structure such a model lacks; the checks below test it, each against a threshold chosen from
measurements (see the constants):

``common_region``  the cameras look at a common region. ``p`` is the point nearest to all optical axes in
    the least-squares sense, ``p = argmin sum_i |(I - d_i d_i^T)(p - c_i)|^2``, i.e. ``A p = b`` with
    ``A = sum_i (I - d_i d_i^T)``, ``b = sum_i (I - d_i d_i^T) c_i`` (``c_i`` centre, ``d_i`` unit axis). With
    nearly parallel axes (a forward-facing capture) ``A`` is singular along the mean axis; a weak prior
    ``p0 = mean(c) + depth * mean(d)`` (``depth``: median depth of the SfM points) regularises it:
    ``(A + eps n I) p = b + eps n p0``. Value: the fraction of cameras for which ``p`` lies in front and
    within the half field of view (the user keeps the plant in frame).
``centre_span``  the centres span more than a line when the views turn around the subject. ``turn``: the
    largest rotation between two cameras (180 deg for an orbit at any elevation); ``line``: ``s2 / s1``, the ratio of the second to the first
    singular value of the centred camera centres (1 for a circle, 0 for a line). A real orbit that turns
    more than :data:`TURN_NEEDS_SPAN_DEG` cannot have collinear centres (cameras on a line looking at one
    region see it from within a half-plane); a linear sweep with little turning passes.
``smooth_motion`` (video, or an image set whose file order follows the path: then breaks near its ends are
    allowed, and the photos beyond them are left out of the model; in its middle a gap in the walk is allowed)
    consecutive frames move smoothly: no change of velocity or angular velocity (per frame of index gap) beyond
    :data:`JUMP_FACTOR` times the 75th percentile speed, and the path does not fold back (successive steps turning
    by more than 120 deg) at more than :data:`MAX_FOLD_FRACTION` of the frames.
``central_points`` the SfM points around ``p`` are a shared multi-view structure: at least
    :data:`MIN_CENTRAL_POINTS` points seen by >= 3 views lie within half the median camera distance of ``p``.

:func:`check_poses` runs them on a pycolmap reconstruction or on
:class:`~tomato_nerf.capture.camera_set.CameraSet` arrays.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from tomato_nerf.capture.camera_set import CameraSet, common_point

MIN_IN_VIEW_FRACTION = 0.9
"""Fraction of cameras that must see the common point p in front and within the half field of view (a user
keeps the plant in frame)."""
TURN_NEEDS_SPAN_DEG = 150.0
"""Above this turn of the viewing axes the centres must not be collinear. A straight sweep past a plant at
distance D turns by 2 atan(L / D): 150 deg needs a sweep 7.5 x longer than the distance, which nobody films."""
MIN_SPAN_RATIO = 0.1
"""s2 / s1 of the centres needed when the views turn more than :data:`TURN_NEEDS_SPAN_DEG`: a circular arc
of 150 deg has 0.37, a full circle 1.0, a tilted or hand-held circle ~1; the collinear failure < 0.05."""
JUMP_FACTOR = 3.0
"""A change of velocity between successive video steps above this x the 75th percentile speed is a jump. A
smooth orbit of n frames changes it by 2 pi / n (0.16 at 40), a user doubling the speed by 1; a frame
registered off the path by d adds ~2 d / step."""
JUMP_MIN_ROTATION_DEG = 5.0
"""Changes of angular velocity below this many degrees per frame are never jumps (hand-held jitter)."""
MAX_FOLD_FRACTION = 0.15
"""Most fraction of video steps that may reverse direction (turn > 120 deg from the step before)."""
ORDERED_STEP_RATIO = 0.5
ORDERED_FRACTION = 0.8
"""An image set counts as ordered when this fraction of its steps are short (:func:`looks_ordered`); one or
two misplaced views (the failure to catch) leave 37 of 39 steps short."""
PHOTO_BREAK_ENDS = 0.15
"""Fraction of a photo set at either end where the path may break off (extra photos before / after the orbit)."""
GAP_CONTEXT_STEPS = 3
"""The walk's direction before and after a gap: its chord over this many steps (one hand-held step is noisy)."""
MIN_CENTRAL_POINTS = 20
"""Fewest SfM points seen by >= 3 views within half the median camera distance of p."""
@dataclass
class PoseCheck:
    """One check: its measured value against its threshold."""

    name: str
    value: float
    threshold: float
    passed: bool
    message: str
    """One line: what was measured and, on failure, what it means."""
    off_path: List[int] = field(default_factory=list)
    """Capture-order indices of the frames this check leaves out of a passing model (``smooth_motion``: the
    photos beyond a break at the ends of the path)."""


@dataclass
class PoseCheckReport:
    """All checks of one reconstruction."""

    checks: List[PoseCheck] = field(default_factory=list)
    focus: Optional[List[float]] = None
    """The common point p the cameras look at (world units of the reconstruction)."""

    @property
    def passed(self) -> bool:
        return all(check.passed for check in self.checks)

    @property
    def off_path(self) -> List[int]:
        """Capture-order indices of the frames the checks leave out (see :attr:`PoseCheck.off_path`)."""
        return sorted({index for check in self.checks for index in check.off_path})

    @property
    def first_failure(self) -> Optional[PoseCheck]:
        return next((check for check in self.checks if not check.passed), None)

    def rows(self) -> List[Tuple[str, str]]:
        """(name, "ok: message" / "FAILED: message") per check, for a summary table."""
        return [(f"pose check: {c.name}", f"{'ok' if c.passed else 'FAILED'}: {c.message}") for c in self.checks]

    @classmethod
    def from_record(cls, record: Dict[str, Any]) -> "PoseCheckReport":
        """The report :meth:`record` wrote (process_data.json's ``summary.pose_checks``)."""
        return cls(checks=[PoseCheck(**check) for check in record["checks"]], focus=record.get("focus"))

    def record(self) -> Dict[str, Any]:
        """JSON-able: {"passed", "focus", "checks": [{name, value, threshold, passed, message, off_path}]}."""
        return {
            "passed": self.passed,
            "focus": self.focus,
            "checks": [{k: (float(v) if isinstance(v, (np.floating, float)) else v) for k, v in asdict(c).items()} for c in self.checks],
        }

    def summary(self) -> str:
        """One line for a log."""
        failure = self.first_failure
        return "all pose checks passed" if failure is None else f"{failure.name}: {failure.message}"


def _angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between unit vectors row by row, by atan2(|a x b|, a.b) (accurate near 0 and 180 deg)."""
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)))


def check_common_region(cameras: CameraSet, focus: np.ndarray) -> PoseCheck:
    to_focus = focus - cameras.centres
    distance = np.linalg.norm(to_focus, axis=1)
    off_axis = _angles_deg(cameras.axes, to_focus / np.maximum(distance, 1e-12)[:, None])
    in_view = off_axis < cameras.half_fov_deg  # also excludes p behind the camera (angle > 90 deg)
    fraction = float(in_view.mean())
    passed = fraction >= MIN_IN_VIEW_FRACTION
    message = (
        f"{int(in_view.sum())} of {len(in_view)} cameras see the common point within the half field of view "
        f"({cameras.half_fov_deg:.0f} deg; median off-axis {np.median(off_axis):.1f} deg, "
        f"{int((off_axis >= 90).sum())} looking away)"
    )
    if not passed:
        message += "; the cameras do not look at one region"
    return PoseCheck("common_region", fraction, MIN_IN_VIEW_FRACTION, passed, message)


def view_turn_deg(rotations: np.ndarray, limit: int = 300) -> float:
    """Largest rotation between two cameras (subsampled to ``limit``): ``2 arccos(min_ij |q_i . q_j|)``
    over unit quaternions. An orbit at any elevation turns 180 deg (opposite cameras differ by a half turn
    about the vertical, although their axes differ by only 180 - 2 x elevation), a sweep by its pan angle."""
    from scipy.spatial.transform import Rotation

    quaternions = Rotation.from_matrix(rotations[:: max(1, len(rotations) // limit)]).as_quat()
    smallest = float(np.abs(quaternions @ quaternions.T).min())
    return float(np.degrees(2.0 * np.arccos(np.clip(smallest, 0.0, 1.0))))


def span_ratio(centres: np.ndarray) -> float:
    """s2 / s1 of the centred camera centres (0: on a line, 1: a circle's spread)."""
    singular = np.linalg.svd(centres - centres.mean(0), compute_uv=False)
    return float(singular[1] / singular[0]) if singular[0] > 0 else 0.0


def check_centre_span(cameras: CameraSet) -> PoseCheck:
    turn, ratio = view_turn_deg(cameras.rotations), span_ratio(cameras.centres)
    needs_span = turn > TURN_NEEDS_SPAN_DEG
    passed = not needs_span or ratio >= MIN_SPAN_RATIO
    message = f"views turn {turn:.0f} deg, centre spread s2/s1 {ratio:.3f}"
    if not passed:
        message = f"camera centres collinear (s2/s1 {ratio:.3f}) while the views turn {turn:.0f} deg"
    elif not needs_span:
        message += f" (a sweep: turn <= {TURN_NEEDS_SPAN_DEG:.0f} deg, a line is possible)"
    return PoseCheck("centre_span", ratio, MIN_SPAN_RATIO if needs_span else 0.0, passed, message)


def check_smooth_motion(cameras: CameraSet, photos: bool = False, focus: Optional[np.ndarray] = None) -> PoseCheck:
    """Jumps: the change of velocity between successive steps, ``|v_{j+1} - v_j|`` with ``v_j = (c_{j+1} - c_j) /
    gap_j``, against the 75th percentile speed; the same with the angular velocity (rotation vector of
    ``R_j^T R_{j+1}`` per frame, in the camera frame). A frame registered off the path makes a spike (in and
    out), a broken path one large change; a smooth orbit changes its velocity by ~2 pi / n of its speed.

    ``photos`` (an image set in file order): a break of the path within the first or last
    :data:`PHOTO_BREAK_ENDS` of the frames is allowed (close-ups before or after the orbit), unless it is a
    spike, a frame off a path that its neighbours continue (``|c_{j+2} - c_j|`` and the rotation
    ``R_j -> R_{j+2}`` per frame within 1.5x the usual step): a wrongly registered view. No fold-back test.
    The photos beyond an allowed break are not trusted: they are the check's ``off_path`` frames (those outside the
    longest unbroken run), which :func:`tomato_nerf.capture.sfm_attempts.run_sfm` leaves out (a repetitive scene can
    register the photos at the ends onto a look-alike).

    A jump in the middle of a photo walk is a gap (deleted photos, a pause) and allowed when its faster step ``j``
    (``s_j = c_{j+1} - c_j``) continues the walk (``p``: :func:`common_point`; ``m``: :data:`GAP_CONTEXT_STEPS`):
    neither view j nor j + 1 is a spike (as above); ``s_j . (c_j - c_{j-m}) > 0`` and ``s_j . (c_{j+1+m} - c_{j+1}) > 0``
    (it goes on forward); ``|angle(R_j, R_{j+1}) - angle_p(c_j, c_{j+1})| <= max(angle_p / 2, JUMP_MIN_ROTATION_DEG)``
    (the views turn as the step sweeps round p); no view before the step lies within half the median step of a view
    after it (the walk covers no stretch twice, unlike a fold)."""
    from scipy.spatial.transform import Rotation

    order = np.arange(len(cameras.centres)) if cameras.order is None else np.asarray(cameras.order)
    if len(order) < 4:
        return PoseCheck("smooth_motion", 0.0, 0.0, True, f"only {len(order)} frames")
    gap = np.maximum(np.diff(order), 1).astype(float)[:, None]
    moves = np.diff(cameras.centres, axis=0)
    velocity = moves / gap
    relative = np.swapaxes(cameras.rotations[:-1], 1, 2) @ cameras.rotations[1:]
    spin = np.degrees(Rotation.from_matrix(relative).as_rotvec()) / gap
    speed, turn = np.linalg.norm(velocity, axis=1), np.linalg.norm(spin, axis=1)
    position_change = np.linalg.norm(np.diff(velocity, axis=0), axis=1)
    rotation_change = np.linalg.norm(np.diff(spin, axis=0), axis=1)
    badness = np.maximum(
        position_change / (JUMP_FACTOR * max(np.percentile(speed, 75), 1e-12)),
        rotation_change / max(JUMP_FACTOR * np.percentile(turn, 75), JUMP_MIN_ROTATION_DEG),
    )
    jumps = badness > 1.0
    off_path: List[int] = []
    gap_after: List[int] = []
    if photos:
        skip_gap = (gap[:-1] + gap[1:])[:, 0]
        skip_move = np.linalg.norm(cameras.centres[2:] - cameras.centres[:-2], axis=1) / skip_gap
        skip = np.swapaxes(cameras.rotations[:-2], 1, 2) @ cameras.rotations[2:]
        skip_turn = np.degrees(Rotation.from_matrix(skip).magnitude()) / skip_gap
        continues = (skip_move <= 1.5 * np.percentile(speed, 75)) & (skip_turn <= 1.5 * np.percentile(turn, 75) + JUMP_MIN_ROTATION_DEG)
        position = np.arange(1, len(order) - 1) / (len(order) - 1)
        middle = (position > PHOTO_BREAK_ENDS) & (position < 1 - PHOTO_BREAK_ENDS)
        counts = continues | middle
        faster = _faster_steps(speed, turn)
        off_path = _beyond_breaks(order, jumps & ~counts, faster)
        spike = np.zeros(len(order), dtype=bool)
        spike[1:-1] = continues
        candidates = np.zeros(len(moves), dtype=bool)
        candidates[faster[jumps & middle]] = True
        candidates &= ~(spike[:-1] | spike[1:])
        walk_on = _continues_walk(cameras, common_point(cameras) if focus is None else np.asarray(focus), candidates)
        in_gap = jumps & middle & walk_on[faster]
        gap_after = [int(order[j]) for j in sorted(set(faster[in_gap]))]
        jumps &= counts & ~in_gap
        badness = np.where(counts & ~in_gap, badness, 0.0)
    moving = speed > 0.25 * np.median(speed)
    both = moving[:-1] & moving[1:]
    folds = both & (_angles_deg(moves[:-1], moves[1:]) > 120.0) & (not photos)
    fold_fraction = float(folds.sum() / max(both.sum(), 1))
    passed = not jumps.any() and fold_fraction <= MAX_FOLD_FRACTION
    message = (
        f"{int(jumps.sum())} jumps (velocity change > {JUMP_FACTOR:.0f}x the usual step), "
        f"{int(folds.sum())} of {int(both.sum())} steps reverse"
    )
    if jumps.any():
        worst = int(np.argmax(badness))
        message += f"; the camera path jumps at frame {int(order[worst + 1])}"
    elif not passed:
        message += "; the path folds back on itself"
    if passed and gap_after:
        message += (f"; {len(gap_after)} gap{'s' if len(gap_after) > 1 else ''} in the walk (a long step on round the "
                    f"common point after frame {', '.join(str(k) for k in gap_after)})")
    off_path = off_path if passed else []  # a failed model is not kept: nothing to leave out of it
    if off_path:
        message += f"; {len(off_path)} photos at the ends break off the path (frames {', '.join(str(k) for k in off_path)}): left out"
    return PoseCheck("smooth_motion", float(jumps.sum() + fold_fraction), MAX_FOLD_FRACTION, passed, message, off_path)


def _continues_walk(cameras: CameraSet, focus: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """Per step of the path: does this ``candidates`` step continue the walk (the rule in :func:`check_smooth_motion`)?
    The first and last steps never do (the walk on one side is unknown)."""
    from scipy.spatial.transform import Rotation

    c, rotations = cameras.centres, cameras.rotations
    walk_on = np.zeros(len(c) - 1, dtype=bool)
    j = np.nonzero(candidates[1:-1])[0] + 1
    if len(j) == 0:
        return walk_on
    step = c[j + 1] - c[j]
    before = c[j] - c[np.maximum(j - GAP_CONTEXT_STEPS, 0)]
    after = c[np.minimum(j + 1 + GAP_CONTEXT_STEPS, len(c) - 1)] - c[j + 1]
    forward = (np.sum(step * before, axis=1) > 0) & (np.sum(step * after, axis=1) > 0)
    to_focus = c - focus
    to_focus = to_focus / np.maximum(np.linalg.norm(to_focus, axis=1, keepdims=True), 1e-12)
    swept = _angles_deg(to_focus[j], to_focus[j + 1])
    turned = np.degrees(Rotation.from_matrix(np.swapaxes(rotations[j], 1, 2) @ rotations[j + 1]).magnitude())
    round_focus = np.abs(turned - swept) <= np.maximum(0.5 * swept, JUMP_MIN_ROTATION_DEG)
    near = 0.5 * float(np.median(np.linalg.norm(np.diff(c, axis=0), axis=1)))
    for k in j[forward & round_focus]:
        across = np.linalg.norm(c[: k + 1, None] - c[None, k + 1 :], axis=-1)
        walk_on[k] = bool(across.min() >= near)
    return walk_on


def _faster_steps(speed: np.ndarray, turn: np.ndarray) -> np.ndarray:
    """For each velocity change (between steps j and j + 1) the faster of its two steps, speed and turn against
    their 75th percentiles."""
    size = speed / max(np.percentile(speed, 75), 1e-12) + turn / max(np.percentile(turn, 75), 1e-12)
    return np.arange(len(size) - 1) + (size[1:] > size[:-1])


def _beyond_breaks(order: np.ndarray, excused: np.ndarray, faster: np.ndarray) -> List[int]:
    """Capture-order indices of the frames outside the longest run of the path unbroken by ``excused`` jumps
    (``excused[j]``: the velocity change between steps j and j + 1; the break is its ``faster`` step)."""
    if not excused.any():
        return []
    cuts = sorted({int(k) for k in faster[excused]})
    bounds = [0] + [k + 1 for k in cuts] + [len(order)]
    start, stop = max(zip(bounds[:-1], bounds[1:]), key=lambda run: run[1] - run[0])
    return [int(order[k]) for k in range(len(order)) if not start <= k < stop]


def check_central_points(cameras: CameraSet, focus: np.ndarray) -> Optional[PoseCheck]:
    if cameras.points is None or cameras.track_lengths is None:
        return None
    radius = 0.5 * float(np.median(np.linalg.norm(cameras.centres - focus, axis=1)))
    near = np.linalg.norm(cameras.points - focus, axis=1) < radius
    shared = int((near & (cameras.track_lengths >= 3)).sum())
    median_track = float(np.median(cameras.track_lengths)) if len(cameras.track_lengths) else 0.0
    passed = shared >= MIN_CENTRAL_POINTS
    message = (
        f"{shared} points seen by >= 3 views near the common point ({int(near.sum())} of {len(near)} points; "
        f"median track {median_track:.1f} views)"
    )
    if not passed:
        message += "; the views share no structure where they look"
    return PoseCheck("central_points", float(shared), float(MIN_CENTRAL_POINTS), passed, message)


def looks_ordered(cameras: CameraSet) -> bool:
    """Were the images taken in this order (a photo walk around the plant, named by the phone)? True when at
    least :data:`ORDERED_FRACTION` of the consecutive steps are shorter than :data:`ORDERED_STEP_RATIO` x the
    median distance between two cameras. An ordered orbit of n views steps 2 sin(pi / n) of the radius,
    the median distance is ~1.41 radii: ratio 0.11 at 40 views, 0.37 at 12; a shuffled set ~1."""
    centres = cameras.centres
    if len(centres) < 8:
        return False
    steps = np.linalg.norm(np.diff(centres, axis=0), axis=1)
    pairwise = np.linalg.norm(centres[:, None] - centres[None], axis=-1)[np.triu_indices(len(centres), 1)]
    return bool((steps < ORDERED_STEP_RATIO * np.median(pairwise)).mean() >= ORDERED_FRACTION)


def check_poses(cameras: Union[CameraSet, Any], is_video: bool, names: Optional[Sequence[str]] = None) -> PoseCheckReport:
    """Run the checks (module docstring) on a :class:`CameraSet` or a pycolmap Reconstruction (``names``: the
    frames in capture order). ``smooth_motion`` runs for a video and for an image set whose names follow the
    path (:func:`looks_ordered`). Fewer than 3 cameras: nothing to check."""
    if not isinstance(cameras, CameraSet):
        cameras = CameraSet.from_reconstruction(cameras, names)
    if len(cameras.centres) < 3:
        return PoseCheckReport()
    focus = common_point(cameras)
    checks = [check_common_region(cameras, focus), check_centre_span(cameras)]
    if is_video or looks_ordered(cameras):
        checks.append(check_smooth_motion(cameras, photos=not is_video, focus=focus))
    central = check_central_points(cameras, focus)
    if central is not None:
        checks.append(central)
    return PoseCheckReport(checks=checks, focus=[float(v) for v in focus])
