"""Writing a capture's masks: candidate methods in order, each checked, the first good set kept.

The target region (:func:`tomato_nerf.capture.target_region.find_target_region`) is found once and, when it comes
from the target's SfM points, grown to the target's foliage carved in 3-D
(:func:`tomato_nerf.capture.hull_checks.carve_foliage`): leaf tips have no SfM points.

Order: the geometry masks (:mod:`tomato_nerf.capture.geometry_masks`); before a far background the
sfm-colour masks are made beside them and the set that agrees best across views is kept (the geometry masks
only by :data:`FAR_GEOMETRY_MARGIN`); then sfm-colour alone; then, before a far background only, the colour indices
(plant): before a near one they take plant-coloured neighbours and floor for the plant in ways the checks do not
always see, so there the capture is refused rather than masked that way unless ``--mask-method plant`` asks for
it. Every set is
held against the SfM model (:mod:`tomato_nerf.capture.mask_checks`: the plant's SfM points inside the masks,
the masks better than chance at picking them out, their visual hull inside the plant's region, multi-view
consistency, the plant-coloured pixels all views place on the target inside the masks); a set that fails is not kept and the next method runs. When every candidate fails, :class:`MasksRejected` says which check failed for each
and what to do. Without an orbit model (a forward-facing capture, no SfM) masks cannot be checked: the default
method writes none (training without masks is always safe), and ``--mask-method plant`` still writes the colour
masks, marked as not checked.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from tomato_nerf.capture import masks as masks_lib
from tomato_nerf.capture.frames import read_frames
from tomato_nerf.capture.geometry_masks import GeometryMasker
from tomato_nerf.capture.hull_checks import carve_foliage, foliage_recall, hull_spill, multiview_consistency
from tomato_nerf.capture.mask_checks import KeypointLabels, MaskCheck, MaskCheckOptions, MaskVerdict, check_masks
from tomato_nerf.capture.sfm_attempts import NEAR_BACKGROUND_FRACTION, near_background_fraction
from tomato_nerf.capture.sfm_masks import orbit_frame, sfm_colour_classifier
from tomato_nerf.capture.target_region import TargetRegion, camera_azimuths, find_target_region
from tomato_nerf.errors import InputError
from tomato_nerf.progress import CONSOLE, progress_bar, step

MaskMaker = Callable[[str, np.ndarray], np.ndarray]


@dataclass
class MaskSource:
    """One method's masks, ready to be drawn."""

    make: MaskMaker
    left_out: Dict[str, float] = field(default_factory=dict)
    """Frames it finds covered by something in front of the plant ({frame: its measure}): given no mask, and left out
    of the scene (:mod:`tomato_nerf.capture.occluded_views`)."""


Candidate = Tuple[str, Callable[[], Tuple[Optional[MaskSource], str]]]
"""(method, build): build() -> (its masks, "") or (None, why the method is unavailable)."""

FAR_GEOMETRY_MARGIN = 0.1
"""Before a far background the geometry masks are kept over the sfm-colour ones only when they agree across
views better by this much (the consistency score alone does not separate the two there)."""
THUMBNAIL_SIZE = 320
"""Masks are scored at most this many px on their long side."""
MIN_CONSISTENCY = 0.4
"""Mean multi-view consistency a mask set needs (:data:`tomato_nerf.capture.hull_checks.CONSISTENCY_FOOTPRINT_PX`:
true masks 0.55-0.79, masks shifted between views 0.07-0.36)."""
MIN_FRAME_CONSISTENCY = 0.2
"""The same in the worst frame."""
MIN_HULL_EXPLAINED = 0.8
"""Mean share of a mask's pixels the masks' visual hull explains (within 1 px of its silhouette): what one view
marks and the others do not confirm is a neighbour, floor or a misplaced outline. True masks 0.87-0.96, kept
geometry and sfm-colour masks 0.83-0.92; colour-index masks with the neighbours in them 0.71-0.76."""
MIN_FRAME_HULL_EXPLAINED = 0.6
"""The same in the worst frame."""
DESCRIPTIONS = {
    "user": "Loading user masks",
    "geometry": "Computing target masks (stereo-labelled colours)",
    "sfm-colour": "Computing plant masks (SfM-labelled colours)",
    "plant": "Computing plant masks (ExG + red, Otsu)",
}


@dataclass
class MaskReport:
    """How the masks came out (the summary's mask rows)."""

    method: str
    """user, geometry, sfm-colour, plant or none."""
    coverage: Optional[float] = None
    """Mean fraction of image pixels inside the masks."""
    coverage_range: Optional[Tuple[float, float]] = None
    consistency: Optional[float] = None
    """Mean multi-view consistency (:func:`tomato_nerf.capture.hull_checks.multiview_consistency`)."""
    consistency_min: Optional[float] = None
    note: str = ""
    """Why a fallback was taken ("" when the requested method ran)."""
    per_frame: Dict[str, Dict[str, float]] = field(default_factory=dict)
    """{frame: {"coverage", "consistency", "recall", "leak"}}."""
    verdict: Optional[MaskVerdict] = None
    """The checks against the SfM model (None: no model to check against)."""
    left_out: Dict[str, float] = field(default_factory=dict)
    """Frames without a mask, to be left out of the scene (:attr:`MaskSource.left_out`)."""

    @property
    def passed(self) -> bool:
        return self.verdict is None or self.verdict.passed

    def check_row(self) -> str:
        """The summary's "mask checks" row."""
        if self.verdict is None:
            return "not checked (no SfM orbit model to check against): look at masks_preview.png before training"
        return self.verdict.summary()


class MasksRejected(InputError):
    """Every mask method's masks failed their checks."""


def mask_candidates(
    scene_dir: Path, names: Sequence[str], method: str, options: Any, reconstruction: Optional[Any],
    region: Optional[TargetRegion],
) -> Tuple[List[Candidate], bool]:
    """(candidates in order of preference, whether the first two are compared rather than tried in turn).

    ``options``: :class:`tomato_nerf.capture.process.SceneOptions`."""
    load = lambda name: next(read_frames(scene_dir / "images", [name]))  # noqa: E731

    def geometry():
        if reconstruction is None:
            return None, "no SfM model"
        masker = None
        if region is not None:
            masker = GeometryMasker.fit(reconstruction, names, load, options.geometry_mask_options, region)
        if masker is None:
            return None, "the cameras orbit no central subject (or stereo found too little of it)"
        return MaskSource(masker.mask, masker.occluded), ""

    def sfm_colour():
        if reconstruction is None:
            return None, "no SfM model"
        with step("Fitting the SfM-labelled colour classifier"):
            classifier = sfm_colour_classifier(reconstruction, names, load, options.sfm_mask_options)
        if classifier is None:
            return None, "too few SfM points near / far from the orbit's axis"
        return MaskSource(lambda name, image: classifier.mask(image)), ""

    def plant():
        return MaskSource(lambda name, image: masks_lib.plant_mask(image, options.mask_options)), ""

    candidates: List[Candidate] = {"geometry": [("geometry", geometry), ("sfm-colour", sfm_colour)],
                                   "sfm-colour": [("sfm-colour", sfm_colour)], "plant": []}[method]
    near = reconstruction is not None and near_background_fraction(reconstruction) >= NEAR_BACKGROUND_FRACTION
    if method == "plant" or not near:
        candidates.append(("plant", plant))
    return candidates, method == "geometry" and reconstruction is not None and not near


def write_masks(
    scene_dir: Path,
    names: Sequence[str],
    options: Any,
    user_masks: Optional[Dict[str, Path]],
    frame_size: Tuple[int, int],
    source_size: Tuple[int, int],
    reconstruction: Optional[Any] = None,
    region: Optional[TargetRegion] = None,
) -> MaskReport:
    """``masks/<name>`` for every frame and ``masks_preview.png`` (frames from all around the orbit).

    ``options``: :class:`tomato_nerf.capture.process.SceneOptions`; ``reconstruction`` (the pycolmap model of the
    frames) enables the geometry and sfm-colour methods and the checks; ``region``: its target region when already
    found (:func:`~tomato_nerf.capture.target_region.find_target_region`). Raises :class:`MasksRejected` when every
    candidate's masks fail their checks (user masks only warn: they are the user's call).
    """
    if user_masks is None and options.mask_method == "none":
        return MaskReport(method="none")
    if region is None and reconstruction is not None:
        region = find_target_region(reconstruction, options.geometry_mask_options.region_options())
    foliage = _foliage_masks(scene_dir, names, options.mask_options) if region is not None else {}
    if region is not None and not region.framed:
        carved, _ = carve_foliage(reconstruction, foliage, region, options.mask_checks, _thumbnail_factor(frame_size))
        if carved is not None:
            region = region.covering(carved.local)
    labels = KeypointLabels.from_model(reconstruction, region, options.mask_checks) if region is not None else None
    score = lambda folder, method, source: _write_mask_folder(  # noqa: E731
        scene_dir, folder, names, method, source, reconstruction, region, labels, options.mask_checks, foliage)
    if user_masks is not None:
        report, folder = score(scene_dir / "masks", "user", MaskSource(
            lambda name, image: masks_lib.user_mask(user_masks[name], source_size, frame_size)))
        if not report.passed:
            CONSOLE.log(f"[yellow]Your masks failed their checks ({report.check_row()}); training on them anyway[/yellow]")
    elif region is None and options.mask_method != "plant":
        why = "no SfM model" if reconstruction is None else (
            "no target region (the cameras orbit no central subject, or SfM found too few points on it)")
        CONSOLE.log(f"[yellow]No masks: {why}, so no mask could be checked (--mask-method plant writes colour masks "
                    "unchecked)[/yellow]")
        return MaskReport(method="none", note=f"no masks written: {why}, so none could be checked")
    else:
        report = _first_good(scene_dir, names, options, reconstruction, region, score)
    _write_preview(scene_dir, [name for name in names if name not in report.left_out], reconstruction)
    return report


def _first_good(scene_dir, names, options, reconstruction, region, score) -> MaskReport:
    """Run the candidates in order; keep the first set that passes (see the module docstring)."""
    candidates, compare_first = mask_candidates(scene_dir, names, options.mask_method, options, reconstruction, region)
    tried: List[Tuple[MaskReport, Path]] = []
    unavailable: List[str] = []
    pending: Optional[Tuple[MaskReport, Path]] = None  # the geometry set, waiting to be compared with sfm-colour
    chosen: Optional[Tuple[MaskReport, Path]] = None
    for method, build in candidates:
        source, why = build()
        entry = None
        if source is None:
            unavailable.append(f"{method}: {why}")
        else:
            entry = score(scene_dir / f".masks_{method}", method, source)
            tried.append(entry)
        if compare_first and method == "geometry" and entry is not None:
            pending = entry
            continue
        if pending is not None:
            entry = pending if entry is None else _more_consistent([pending, entry])
            pending = None
        if entry is None:
            continue
        if entry[0].passed:
            chosen = entry
            break
        CONSOLE.log(f"[yellow]{entry[0].method} masks failed their checks: {entry[0].check_row()}[/yellow]")
    for report, folder in tried:
        if chosen is None or folder != chosen[1]:
            shutil.rmtree(folder, ignore_errors=True)
    if chosen is None:
        failed = "; ".join(f"{r.method}: {r.verdict.brief() if r.verdict else r.check_row()}" for r, _ in tried)
        raise MasksRejected(
            f"no mask method gave masks that hold the plant the cameras orbit ({failed})",
            fix="give your own masks with --masks DIR, train without masks with --mask-method none, ask for colour "
                "masks with --mask-method plant (any plant-coloured neighbour or floor joins them), or film again at the "
                "plant's height with the plant filling most of the frame",
        )
    report, folder = chosen
    masks_dir = scene_dir / "masks"
    if masks_dir.exists():
        shutil.rmtree(masks_dir)
    folder.rename(masks_dir)
    notes = unavailable + [f"{r.method} failed its checks" for r, _ in tried if r is not report and not r.passed]
    compared = [r for r, _ in tried if r.method in ("geometry", "sfm-colour") and r.consistency is not None]
    if compare_first and len(compared) == 2 and any(r is report for r in compared):
        notes.append("kept the more consistent of " + ", ".join(f"{r.method} {r.consistency:.2f}" for r in compared))
    report.note = "; ".join(notes)
    if report.note:
        CONSOLE.log(f"Masks: kept {report.method} ({report.note})")
    return report


def _more_consistent(pair: List[Tuple[MaskReport, Path]]) -> Tuple[MaskReport, Path]:
    """Of (geometry, sfm-colour), the passing set with the better consistency, geometry handicapped by the margin."""
    passing = [entry for entry in pair if entry[0].passed] or pair
    handicap = lambda r: FAR_GEOMETRY_MARGIN if r.method == "geometry" and len(passing) > 1 else 0.0  # noqa: E731
    return max(passing, key=lambda entry: (entry[0].consistency or 0.0) - handicap(entry[0]))


def _thumbnail_factor(shape: Tuple[int, ...]) -> int:
    """Every k-th pixel of a frame of ``shape`` makes its scoring thumbnail (<= :data:`THUMBNAIL_SIZE` px)."""
    return max(1, int(np.ceil(max(shape[:2]) / THUMBNAIL_SIZE)))


def _thumbnail(image: np.ndarray) -> np.ndarray:
    """Nearest downscale of a frame or mask for scoring."""
    factor = _thumbnail_factor(image.shape)
    return image[factor // 2 :: factor, factor // 2 :: factor]


def _foliage_masks(
    scene_dir: Path, names: Sequence[str], colour_options: Optional[masks_lib.MaskOptions]
) -> Dict[str, np.ndarray]:
    """Every frame's plant-coloured pixels (:func:`tomato_nerf.capture.masks.plant_mask`) at scoring size."""
    with step("Finding the plant-coloured pixels of every frame"):
        return {name: masks_lib.plant_mask(_thumbnail(image), colour_options)
                for name, image in zip(names, read_frames(scene_dir / "images", names))}


def _write_mask_folder(
    scene_dir: Path, folder: Path, names: Sequence[str], method: str, source: MaskSource,
    reconstruction: Optional[Any], region: Optional[TargetRegion], labels: Optional[KeypointLabels],
    check_options: MaskCheckOptions, foliage: Dict[str, np.ndarray],
) -> Tuple[MaskReport, Path]:
    """Write one method's masks to ``folder`` and check them (coverage, consistency, the SfM keypoints, the
    target's foliage: ``foliage``, :func:`_foliage_masks`); the frames it leaves out get none."""
    folder.mkdir(exist_ok=True)
    names = [name for name in names if name not in source.left_out]
    masks: Dict[str, np.ndarray] = {}
    factor = 1
    with progress_bar() as progress:
        for name, image in progress.track(
            zip(names, read_frames(scene_dir / "images", names)), total=len(names), description=DESCRIPTIONS[method]
        ):
            mask = source.make(name, image)
            masks_lib.save_mask(folder / name, mask)
            factor = _thumbnail_factor(mask.shape)
            masks[name] = _thumbnail(mask)
    coverage = {name: float(mask.mean()) for name, mask in masks.items()}
    report = MaskReport(
        method=method,
        coverage=float(np.mean(list(coverage.values()))) if coverage else 0.0,
        coverage_range=(min(coverage.values()), max(coverage.values())) if coverage else None,
        per_frame={name: {"coverage": value} for name, value in coverage.items()},
        left_out=dict(source.left_out),
    )
    if region is None or len(masks) < 3:
        return report, folder
    with step(f"Checking the {method} masks against the SfM model"):
        consistency = multiview_consistency(reconstruction, masks, region, scale=factor)
        verdict = check_masks(labels, masks, check_options, scale=factor)
        spill = hull_spill(reconstruction, masks, region, scale=factor)
        held, foliage_why = foliage_recall(reconstruction, masks, foliage, region, check_options, scale=factor)
    for name, (value, explained) in consistency.items():
        report.per_frame[name].update(consistency=value, hull_explained=explained)
    for name, values in verdict.per_frame.items():
        report.per_frame[name].update(values)
    for name, value in held.items():
        report.per_frame[name]["foliage_recall"] = value
    values = np.array(list(consistency.values()))
    report.consistency, report.consistency_min = float(values[:, 0].mean()), float(values[:, 0].min())
    explained, worst_explained = float(values[:, 1].mean()), float(values[:, 1].min())
    verdict.checks.append(MaskCheck(
        "multiview_consistency", report.consistency, MIN_CONSISTENCY,
        report.consistency >= MIN_CONSISTENCY and report.consistency_min >= MIN_FRAME_CONSISTENCY,
        f"multi-view consistency {report.consistency:.2f} mean, {report.consistency_min:.2f} worst frame (at least "
        f"{MIN_CONSISTENCY:.2f} / {MIN_FRAME_CONSISTENCY:.2f})",
        f"multi-view consistency {report.consistency:.2f} (worst {report.consistency_min:.2f}; {MIN_CONSISTENCY:.2f} / "
        f"{MIN_FRAME_CONSISTENCY:.2f} needed)",
    ))
    verdict.checks.append(MaskCheck(
        "hull_explained", explained, MIN_HULL_EXPLAINED,
        explained >= MIN_HULL_EXPLAINED and worst_explained >= MIN_FRAME_HULL_EXPLAINED,
        f"{100 * explained:.0f} % of the masks' pixels lie on the visual hull of all views' masks (worst frame "
        f"{100 * worst_explained:.0f} %; at least {100 * MIN_HULL_EXPLAINED:.0f} % / {100 * MIN_FRAME_HULL_EXPLAINED:.0f} "
        "%: less means one view marks what the others do not, a neighbour or floor)",
        f"on the masks' visual hull {100 * explained:.0f} % (worst {100 * worst_explained:.0f} %; "
        f"{100 * MIN_HULL_EXPLAINED:.0f} / {100 * MIN_FRAME_HULL_EXPLAINED:.0f} % needed)",
    ))
    verdict.checks.append(MaskCheck(
        "hull_spill", spill, check_options.max_hull_spill, spill <= check_options.max_hull_spill,
        f"{100 * spill:.0f} % of the masks' visual hull lies outside the plant's region (at most "
        f"{100 * check_options.max_hull_spill:.0f} %: more means the masks hold floor, walls or sky in every view)",
        f"visual hull outside the plant's region {100 * spill:.0f} % (at most {100 * check_options.max_hull_spill:.0f} %)",
    ))
    if len(held) >= check_options.min_views:
        verdict.add_foliage(_foliage_check(held, len(masks), check_options))
    else:
        verdict.notes.append(f"foliage not checked ({foliage_why or f'{len(held)} views scored'})")
    report.verdict = verdict
    return report, folder


def _foliage_check(held: Dict[str, float], views: int, options: MaskCheckOptions) -> MaskCheck:
    """The target's foliage inside the masks (:func:`tomato_nerf.capture.hull_checks.foliage_recall`)."""
    values = np.array(list(held.values()))
    worst = min(held, key=held.get)
    return MaskCheck(
        "foliage_recall", float(values.mean()), options.min_foliage_recall,
        values.mean() >= options.min_foliage_recall and held[worst] >= options.min_frame_foliage_recall,
        f"the masks hold {100 * values.mean():.0f} % of the plant-coloured pixels all views place on the target "
        f"(worst view {100 * held[worst]:.0f} %, {worst}; {len(held)} of {views} views scored; at least "
        f"{100 * options.min_foliage_recall:.0f} % / {100 * options.min_frame_foliage_recall:.0f} %: less means "
        "leaves are missing from the masks)",
        f"target's plant colours in the masks {100 * values.mean():.0f} % (worst {100 * held[worst]:.0f} %; "
        f"{100 * options.min_foliage_recall:.0f} / {100 * options.min_frame_foliage_recall:.0f} % needed)",
    )


def preview_indices(count: int, azimuths: Optional[np.ndarray] = None, tiles: int = 12) -> List[int]:
    """Which frames the contact sheet shows: evenly spaced in azimuth around the orbit when known, else in name order."""
    if count == 0:
        return []
    if azimuths is None:
        return list(range(0, count, max(1, count // tiles)))[:tiles]
    order = np.argsort(azimuths)
    return sorted(int(order[k]) for k in np.linspace(0, count, min(tiles, count), endpoint=False).astype(int))


def _write_preview(scene_dir: Path, names: Sequence[str], reconstruction: Optional[Any]) -> None:
    shown = [names[k] for k in preview_indices(len(names), _azimuths(reconstruction, names))]
    masks_lib.contact_sheet(
        list(read_frames(scene_dir / "images", shown)), [masks_lib.load_mask(scene_dir / "masks" / name) for name in shown]
    ).save(scene_dir / "masks_preview.png")


def _azimuths(reconstruction: Optional[Any], names: Sequence[str]) -> Optional[np.ndarray]:
    """Each frame's camera azimuth about the orbit's axis (None without a model or when a frame has no pose)."""
    if reconstruction is None:
        return None
    by_name = {image.name: image for image in reconstruction.images.values() if image.has_pose}
    if not all(name in by_name for name in names) or len(names) < 3:
        return None
    centres = np.array([by_name[name].projection_center() for name in names])
    centroid, axis, _ = orbit_frame(centres)
    e1 = np.linalg.svd(centres - centroid, full_matrices=False)[2][0]
    return camera_azimuths(centres, centroid, np.stack([e1, np.cross(axis, e1), axis]))
