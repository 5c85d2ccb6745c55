"""Camera poses by structure-from-motion with pycolmap (COLMAP's library; no binary, CPU SIFT).

Steps (Schoenberger & Frahm 2016, "Structure-from-Motion Revisited"): SIFT feature extraction
with one shared camera, feature matching (sequential for video frames, exhaustive for small image
sets), incremental mapping; the model with the most registered images is kept. Its poses then go through
the sanity checks of :mod:`tomato_nerf.capture.pose_checks` (repetitive texture can give a wrong model with a
good reprojection error); when they fail, SfM is retried with the strategies of :func:`strategies`, and when
every attempt fails the run stops with an InputError naming the problem. A model that passes is held against
the matched pairs (:mod:`tomato_nerf.capture.view_graph`): when look-alike views of a repetitive scene were
matched, those pairs are dropped and the rest mapped twice; the two mappings must agree. The result is
written as nerfstudio's ``transforms.json`` with ``nerfstudio.process_data.colmap_utils.colmap_to_json``
(OPENCV intrinsics and distortion kept, OpenGL camera axes, ``applied_transform``), its sparse
points as ``sparse_pc.ply`` and, optionally, per-image sparse depth (:func:`write_sparse_depth`).
"""

from __future__ import annotations

import contextlib
import json
import shutil
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Dict, Iterator, List, Literal, Optional, Sequence

import numpy as np

from tomato_nerf.capture.pose_checks import (
    AGREE_POSITION_FRACTION, AGREE_ROTATION_DEG, MIN_AGREEMENT, CameraSet, PoseCheckReport, check_poses, pose_agreement,
)
from tomato_nerf.capture.view_graph import ViewGraphReport, contradicted_pairs, drop_pairs
from tomato_nerf.progress import CONSOLE, progress_bar, step
from tomato_nerf.errors import InputError

Matching = Literal["auto", "sequential", "exhaustive"]
CameraModelName = Literal["OPENCV", "SIMPLE_RADIAL", "RADIAL", "PINHOLE", "SIMPLE_PINHOLE"]


@dataclass
class SfmOptions:
    """What can be tuned in the SfM step (defaults suit a phone video of one plant)."""

    matching: Matching = "auto"
    """sequential (neighbouring frames + the loop closing last->first frames) or exhaustive (all pairs);
    auto: sequential for video, exhaustive for image sets up to ``exhaustive_max_images``."""
    exhaustive_max_images: int = 150
    sequential_overlap: int = 10
    """Each frame is matched with this many following frames (and quadratically spaced ones further on)."""
    camera_model: CameraModelName = "SIMPLE_RADIAL"
    """COLMAP camera model shared by all frames, written to transforms.json as nerfstudio's OPENCV model.
    SIMPLE_RADIAL (f, cx, cy, k1; COLMAP's default) is stable at any resolution; OPENCV (fx, fy, k1, k2, p1, p2)
    suits large sharp frames but is ill-conditioned on small ones; SIMPLE_PINHOLE for distortion-free renders."""
    max_num_features: int = 8192
    """Most SIFT features kept per image."""
    affine_features: Optional[bool] = None
    """Affine-adapted SIFT with domain-size pooling (more and better matches on leaves, ~3x slower
    extraction); None: on for frames up to ``affine_max_size`` px on the long side."""
    affine_max_size: int = 1024
    guided_matching: bool = True
    """Re-match each verified pair guided by its epipolar geometry (more inliers, more accurate poses)."""
    max_reproj_error: float = 4.0
    """Observations with a reprojection error above this (px) are dropped after each bundle adjustment
    (COLMAP's filter_max_reproj_error). Measured (plain SIFT, exhaustive, 1 thread): 4 -> 2 px takes the
    median rotation error of a 40-view 256 px regular-texture greenhouse orbit from 0.63 to 0.34 deg and of
    a random-texture one from 0.068 to 0.065 deg, but that of the 32-view 320 px orbit before a background at
    infinity (tests/capture) from 0.18 to 0.71 deg (84 % of the views within 1 deg / 1 %): so 4 by default,
    2 in the strict retry (:data:`STRICT_MAX_REPROJ_PX`)."""
    refine_near_background: bool = True
    """When the model shows a near background (floor, walls, neighbours: see :func:`near_background_fraction`),
    map the same matches again with the 2 px point filter and keep that model if it passes the checks."""
    strict_remap_tries: int = 2
    """Mapper seeds the 2 px re-map tries (the first whose model passes the checks is kept). With several threads
    COLMAP's incremental mapper is not deterministic: one try of a regular-texture capture (seed 102) put a
    jump in the camera path, and the 4 px model kept instead had 0.85 deg median rotation error (0.22 deg when
    the re-map passes)."""
    min_registered_fraction: float = 0.5
    """Fail when fewer than this fraction of the frames get a pose."""
    num_threads: int = -1
    """CPU threads for COLMAP (-1: all). With several threads COLMAP's incremental mapper is not deterministic; with 1
    the poses are (measured, 40-view 256 px regular-texture orbits, twice each: seed 101 identical poses, seed 102
    the same refusal; 87 s against 72 s with 2 threads)."""
    seed: int = 0
    """Random seed of COLMAP's RANSAC and mapper."""
    verbose: bool = False
    """Show COLMAP's own log."""
    pose_checks: bool = True
    """Check that the poses are the capture made (cameras look at one region, centres span more than a line
    when the views turn, a video moves smoothly); on failure retry SfM, then stop with the problem.
    --no-pose-checks keeps the first model whatever it looks like."""
    retries: bool = True
    """When the pose checks fail, retry with other matching (sequential in file order + loop closure /
    exhaustive) and then stricter matching and mapping; --no-retries fails at once."""


@dataclass
class Strategy:
    """One way to run SfM: its matching and how it differs from the options' features and thresholds."""

    name: str
    matching: str
    """sequential or exhaustive"""
    strict: bool = False
    """Stricter matching and mapping: Lowe's ratio test at :data:`STRICT_RATIO` (default 0.8: an ambiguous,
    repeated feature has a second-best match almost as close), >= 20 inliers per pair, points kept under
    :data:`STRICT_MAX_REPROJ_PX`."""
    plain_features: bool = False
    """Plain SIFT (no affine shape / domain-size pooling: fewer features that match a repeated pattern's
    other copies under a skew); features are extracted again when the first attempt used affine SIFT."""


STRICT_RATIO = 0.7
STRICT_MAX_REPROJ_PX = 2.0


@dataclass
class SfmResult:
    """The chosen reconstruction and how it went."""

    reconstruction: "pycolmap.Reconstruction"  # noqa: F821
    num_images: int
    num_models: int
    checks: PoseCheckReport = field(default_factory=PoseCheckReport)
    """The pose checks of the chosen model (empty with --no-pose-checks)."""
    attempts: List[str] = field(default_factory=list)
    """The strategies that ran, in order, each with its outcome (the last one is the chosen model's)."""
    view_graph: Optional[ViewGraphReport] = None
    """The matched pairs the first passing model contradicted (look-alike views; None with --no-pose-checks)."""

    @property
    def num_registered(self) -> int:
        return self.reconstruction.num_reg_images()

    @property
    def mean_reprojection_error(self) -> float:
        return float(self.reconstruction.compute_mean_reprojection_error())


@contextlib.contextmanager
def _colmap_log(verbose: bool) -> Iterator[None]:
    import pycolmap

    previous = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = 0 if verbose else 2
    try:
        yield
    finally:
        pycolmap.logging.minloglevel = previous


def _use_affine(image_dir: Path, names: Sequence[str], options: SfmOptions) -> bool:
    if options.affine_features is not None:
        return options.affine_features
    from PIL import Image

    with Image.open(image_dir / names[0]) as image:
        return max(image.size) <= options.affine_max_size


def _extract_features(database: Path, image_dir: Path, names: Sequence[str], options: SfmOptions) -> None:
    """SIFT on the CPU, in chunks so that a progress bar can follow; one camera for all frames."""
    import pycolmap

    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = options.camera_model
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = options.num_threads
    extraction.use_gpu = False
    extraction.sift.max_num_features = options.max_num_features
    if _use_affine(image_dir, names, options):
        extraction.sift.estimate_affine_shape = True
        extraction.sift.domain_size_pooling = True
    chunk = 8
    with progress_bar() as progress:
        task = progress.add_task("Extracting SIFT features", total=len(names))
        for start in range(0, len(names), chunk):
            pycolmap.extract_features(
                database,
                image_dir,
                image_names=list(names[start : start + chunk]),
                camera_mode=pycolmap.CameraMode.SINGLE,
                reader_options=reader,
                extraction_options=extraction,
                device=pycolmap.Device.cpu,
            )
            if start == 0:
                db = pycolmap.Database.open(database)
                try:
                    reader.existing_camera_id = db.read_all_cameras()[0].camera_id
                finally:
                    db.close()
            progress.update(task, completed=min(start + chunk, len(names)))


def loop_closure_pairs(names: Sequence[str], overlap: int) -> List[tuple]:
    """Pairs between the first and last ``overlap`` frames: an orbit ends where it started."""
    count = len(names)
    if count <= 2 * overlap:
        return []
    head, tail = names[:overlap], names[count - overlap :]
    return [(a, b) for a in head for b in tail]


def _match(
    database: Path, work_dir: Path, names: Sequence[str], matching: str, options: SfmOptions, strict: bool = False
) -> None:
    import pycolmap

    matcher = pycolmap.FeatureMatchingOptions()
    matcher.num_threads = options.num_threads
    matcher.use_gpu = False
    matcher.guided_matching = options.guided_matching
    verification = pycolmap.TwoViewGeometryOptions()
    if strict:
        matcher.sift.max_ratio = STRICT_RATIO
        verification.min_num_inliers = 20
    if matching == "exhaustive":
        with step(f"Matching all {len(names) * (len(names) - 1) // 2} image pairs"):
            pycolmap.match_exhaustive(
                database, matching_options=matcher, verification_options=verification, device=pycolmap.Device.cpu
            )
        return
    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = options.sequential_overlap
    pairing.quadratic_overlap = True
    pairing.loop_detection = False  # needs a vocabulary tree download; the pairs below close the orbit
    with step(f"Matching neighbouring frames (overlap {pairing.overlap})"):
        pycolmap.match_sequential(
            database, matching_options=matcher, pairing_options=pairing, verification_options=verification,
            device=pycolmap.Device.cpu,
        )
    pairs = loop_closure_pairs(names, options.sequential_overlap)
    if pairs:
        pair_file = work_dir / "loop_pairs.txt"
        pair_file.write_text("".join(f"{a} {b}\n" for a, b in pairs))
        imported = pycolmap.ImportedPairingOptions()
        imported.match_list_path = str(pair_file)
        with step(f"Matching {len(pairs)} loop-closure pairs (last frames -> first frames)"):
            pycolmap.match_image_pairs(
                database, matching_options=matcher, pairing_options=imported, verification_options=verification,
                device=pycolmap.Device.cpu,
            )


def _map(
    database: Path, image_dir: Path, work_dir: Path, num_images: int, options: SfmOptions, strict: bool = False
) -> Dict[int, object]:
    import pycolmap

    mapping = pycolmap.IncrementalPipelineOptions()
    mapping.num_threads = options.num_threads
    mapping.random_seed = options.seed
    mapping.multiple_models = True
    mapping.min_model_size = 3
    mapping.mapper.filter_max_reproj_error = min(options.max_reproj_error, STRICT_MAX_REPROJ_PX) if strict else options.max_reproj_error
    models_dir = work_dir / "models"
    if models_dir.exists():
        shutil.rmtree(models_dir)
    models_dir.mkdir(parents=True)
    with progress_bar() as progress:
        task = progress.add_task("Incremental mapping (registered images)", total=num_images)
        return pycolmap.incremental_mapping(
            database,
            image_dir,
            work_dir / "models",
            options=mapping,
            next_image_callback=lambda: progress.advance(task),
        )


def _map_again(image_dir: Path, names: Sequence[str], work_dir: Path, options: SfmOptions, seed: int,
               strict: bool) -> Dict[int, object]:
    """The database's current matches mapped again with mapper seed ``seed`` (COLMAP's log as the options say)."""
    import pycolmap

    pycolmap.set_random_seed(seed)
    with _colmap_log(options.verbose):
        return _map(work_dir / "database.db", image_dir, work_dir, len(names), replace(options, seed=seed), strict=strict)


def _largest(models: Dict[int, object]):
    """The model with the most registered images, or None when there is none."""
    return max(models.values(), key=lambda r: r.num_reg_images()) if models else None


def strategies(names: Sequence[str], is_video: bool, options: SfmOptions) -> List[Strategy]:
    """The attempts in order: the default matching (sequential for video or many images, else exhaustive);
    then the other matching (an image set in file order as a sequence with the loop-closure pairs: a walk
    around the plant; a video exhaustively when it has at most ``exhaustive_max_images`` frames); then
    plain SIFT with the strict ratio test and point filter, sequential with loop closure (measured alone on a
    40-view 256 px regular-texture orbit: 40/40 within 1 deg / 1 %, median 0.13 deg, 0.24 % of the radius).
    pycolmap's vocabulary-tree loop detection and matching need a tree file downloaded from the internet,
    so they are not among the retries (offline)."""
    first = options.matching
    if first == "auto":
        first = "sequential" if is_video or len(names) > options.exhaustive_max_images else "exhaustive"
    attempts = [Strategy("default " + first, first)]
    if not options.retries:
        return attempts
    if first == "exhaustive":
        attempts.append(Strategy("sequential (file order) + loop closure", "sequential"))
    elif len(names) <= options.exhaustive_max_images:
        attempts.append(Strategy("exhaustive", "exhaustive"))
    attempts.append(Strategy(f"plain SIFT, ratio test {STRICT_RATIO}, sequential + loop closure", "sequential", True, True))
    return attempts


def _attempt(
    strategy: Strategy, image_dir: Path, names: Sequence[str], work_dir: Path, options: SfmOptions, reuse_features: bool
) -> Dict[int, object]:
    """Features (those of the attempt before when ``reuse_features`` and they suit: the matches are cleared),
    matching, mapping."""
    import pycolmap

    database = work_dir / "database.db"
    if strategy.plain_features and options.affine_features is not False:
        affine_before = _use_affine(image_dir, names, options)
        options = replace(options, affine_features=False)
        reuse_features = reuse_features and not affine_before
    if reuse_features:
        db = pycolmap.Database.open(database)
        try:
            db.clear_matches()
            db.clear_two_view_geometries()
        finally:
            db.close()
    else:
        if database.exists():
            database.unlink()
        _extract_features(database, image_dir, names, options)
    _match(database, work_dir, names, strategy.matching, options, strategy.strict)
    return _map(database, image_dir, work_dir, len(names), options, strategy.strict)


NEAR_BACKGROUND_FRACTION = 0.03
"""Measured fractions (:func:`near_background_fraction`): 0.35-0.52 on greenhouse-like captures with a random
texture (floor, walls 2.4-3.7 m away), 0.086 with a regular one (its repeated features triangulate less),
0.00 on orbits before a background at infinity (no parallax: its points are not triangulated, or lie beyond
10 orbit radii)."""


def near_background_fraction(reconstruction) -> float:
    """Fraction of the points seen in >= 3 views that lie 1.2-10 orbit radii from the orbit's axis."""
    from tomato_nerf.capture.sfm_masks import orbit_frame, radial_distance

    centres = np.array([image.projection_center() for image in reconstruction.images.values() if image.has_pose])
    points = [p.xyz for p in reconstruction.points3D.values() if p.track.length() >= 3]
    if len(centres) < 3 or not points:
        return 0.0
    rho = radial_distance(np.array(points), *orbit_frame(centres))
    return float(np.mean((rho > 1.2) & (rho < 10.0)))


def _outcome(model, total: int, report: PoseCheckReport) -> str:
    """One log line of an attempt's model: registered views, reprojection error, the checks."""
    return f"{model.num_reg_images()}/{total} registered, {model.compute_mean_reprojection_error():.2f} px, {report.summary()}"


def _refine_near_background(best, report, image_dir: Path, names: Sequence[str], work_dir: Path, is_video: bool,
                            options: SfmOptions, attempts: List[str], strict: bool = False, source: Optional[Path] = None):
    """Map the database's matches again with the :data:`STRICT_MAX_REPROJ_PX` point filter; keep that model when
    it registers as many views and passes the checks. Measured (40-view 256 px greenhouse orbits, plain SIFT,
    exhaustive): median rotation error 0.63 -> 0.34 deg on a regular texture (92.5 -> 100 % of the views within
    1 deg / 1 %), 0.068 -> 0.065 deg on a random one; before a background at infinity the same filter made
    it worse (0.18 -> 0.71 deg), hence only with a near background. Up to ``strict_remap_tries`` mapper seeds; when
    none passes, the first model is kept only if it is repeatable (:func:`_check_repeatable`; ``strict``: its
    attempt's point filter)."""
    for attempt in range(max(1, options.strict_remap_tries)):
        seed = options.seed + attempt
        refined = _largest(_map_again(image_dir, names, work_dir, options, seed, strict=True))
        if refined is None:
            continue
        refined_report = check_poses(refined, is_video, names)
        outcome = _outcome(refined, len(names), refined_report)
        keep = refined_report.passed and refined.num_reg_images() >= best.num_reg_images()
        entry = f"near background: mapped again with a {STRICT_MAX_REPROJ_PX:g} px point filter (mapper seed {seed}): {outcome}"
        if keep:
            attempts.append(entry)  # the model kept is the last entry
        else:
            attempts.insert(len(attempts) - 1, entry + " (not kept)")
        CONSOLE.log(f"SfM near background: re-mapped with a {STRICT_MAX_REPROJ_PX:g} px point filter (seed {seed}): {outcome}" + ("" if keep else " -- not kept"))
        if keep:
            return refined, refined_report
    _check_repeatable(best, image_dir, names, work_dir, options, strict, attempts, source)
    return best, report


def _check_repeatable(best, image_dir: Path, names: Sequence[str], work_dir: Path, options: SfmOptions, strict: bool,
                      attempts: List[str], source: Optional[Path]) -> None:
    """The first model, kept when no strict re-map passed, must be what its matches determine: mapped again with
    another mapper seed (same matches and filter), at least :data:`MIN_AGREEMENT` of the views must agree
    (:func:`pose_agreement`), else InputError. The case it guards: a regular-texture capture (seed 102) whose
    strict re-map jumped and whose kept model had drifted 0.85 deg (38 % of the views within 1 deg / 1 %)."""
    seed = options.seed + max(1, options.strict_remap_tries)
    again = _largest(_map_again(image_dir, names, work_dir, options, seed, strict))
    share, views = (0.0, 0) if again is None else pose_agreement(
        CameraSet.from_reconstruction(best, names), CameraSet.from_reconstruction(again, names))
    line = f"repeat: mapped again (mapper seed {seed}): {share:.0%} of {views} common views agree within {AGREE_ROTATION_DEG:g} deg and {AGREE_POSITION_FRACTION:.0%}"
    attempts.insert(len(attempts) - 1, line)
    CONSOLE.log(f"SfM {line}")
    if share < MIN_AGREEMENT:
        raise InputError(
            f"SfM poses are not repeatable: two mappings of the same matches disagree ({share:.0%} of {views} views "
            f"within {AGREE_ROTATION_DEG:g} deg and {AGREE_POSITION_FRACTION:.0%} of the orbit radius, "
            f"{MIN_AGREEMENT:.0%} needed)",
            path=source or image_dir,
            fix="the capture constrains the cameras too weakly: film closer with more overlap, or put non-repeating "
            "texture (a patterned cloth, newspaper) around the pot; --no-pose-checks keeps these poses anyway",
        )


LOOKALIKE_AGREE_ROTATION_DEG = 0.5
LOOKALIKE_AGREE_POSITION_FRACTION = 0.005
"""With look-alike views the two mappings must agree within half the accuracy asked of the poses (1 deg, 1 %): they
share the matches, so they can share an error too (regular-texture seed 102: agreeing on 100 % of the views within
1 deg / 1 %, the kept model held 87.5 % of them within 1 deg / 1 % of the truth)."""
LOOKALIKE_MAPPINGS = (("4 px point filter", False, 0), (f"{STRICT_MAX_REPROJ_PX:g} px point filter", True, 1))
"""The two mappings of a look-alike capture's remaining pairs: (label, strict point filter, mapper seed offset)."""


def _remap_without_lookalikes(graph: ViewGraphReport, image_dir: Path, names: Sequence[str], work_dir: Path, is_video: bool,
                              options: SfmOptions, attempts: List[str], need: int):
    """Drop the pairs the model contradicts (:mod:`tomato_nerf.capture.view_graph`) and map the rest twice, with the
    4 px and the 2 px point filter and different mapper seeds. Both must register ``need`` views, pass the
    checks and agree (:func:`pose_agreement`) within :data:`LOOKALIKE_AGREE_ROTATION_DEG` and
    :data:`LOOKALIKE_AGREE_POSITION_FRACTION`, else the problem (a line; the next strategy runs): with look-alike
    views the matches that are left may not pin the poses down (measured on a regular-texture orbit, seed 102:
    the 4 px and 2 px mappings held 27.5 % and 67.5 % of the views within 1 deg / 1 %, focal +9.7 / +5.7 %).
    The 2 px model is kept (the more accurate one where both agree)."""
    drop_pairs(work_dir / "database.db", graph.contradicted)
    kept = []
    for label, strict, seed_offset in LOOKALIKE_MAPPINGS:
        seed = options.seed + seed_offset
        models = _map_again(image_dir, names, work_dir, options, seed, strict)
        problem = _registration_problem(models, len(names), need)
        model = _largest(models) if problem is None else None
        report = check_poses(model, is_video, names) if model is not None else None
        outcome = problem or _outcome(model, len(names), report)
        line = f"look-alike views: {len(graph.contradicted)} contradicted pairs dropped, mapped again ({label}, mapper seed {seed}): {outcome}"
        attempts.append(line)
        CONSOLE.log(f"SfM {line}")
        if model is None or not report.passed:
            return (f"{graph.summary()} (look-alike views of repetitive structure), and without them the model "
                    f"{'registers too few views' if model is None else 'fails the check ' + report.summary()}")
        kept.append((model, report))
    (first, _), (second, second_report) = kept
    cameras = CameraSet.from_reconstruction(first, names), CameraSet.from_reconstruction(second, names)
    loose, _ = pose_agreement(*cameras)
    share, views = pose_agreement(*cameras, LOOKALIKE_AGREE_ROTATION_DEG, LOOKALIKE_AGREE_POSITION_FRACTION)
    line = (f"look-alike views: the two mappings agree on {share:.0%} of {views} views within {LOOKALIKE_AGREE_ROTATION_DEG:g} deg "
            f"and {LOOKALIKE_AGREE_POSITION_FRACTION:.1%} ({loose:.0%} within {AGREE_ROTATION_DEG:g} deg and {AGREE_POSITION_FRACTION:.0%})")
    attempts.insert(len(attempts) - 1, line)
    CONSOLE.log(f"SfM {line}")
    if share < MIN_AGREEMENT:
        return (f"{graph.summary()} (look-alike views of repetitive structure), and without them two mappings disagree "
                f"({share:.0%} of {views} views within {LOOKALIKE_AGREE_ROTATION_DEG:g} deg and "
                f"{LOOKALIKE_AGREE_POSITION_FRACTION:.1%} of the orbit radius, {MIN_AGREEMENT:.0%} needed)")
    return second, second_report


def _leave_out_off_path(model, report: PoseCheckReport, names: Sequence[str], need: int, attempts: List[str], source: Path) -> None:
    """Deregister the frames the checks do not trust (:attr:`PoseCheckReport.off_path`: photos beyond a break at the
    ends of the path, e.g. views registered onto a look-alike plant); InputError when fewer than ``need`` are left."""
    dropped = {names[index] for index in report.off_path}
    if not dropped:
        return
    for image in model.images.values():
        if image.name in dropped and image.has_pose:
            model.deregister_frame(image.frame_id)
    line = (f"left out {len(dropped)} photos whose poses break off the path at its ends ({', '.join(sorted(dropped))}; "
            f"a repetitive scene can register a view onto a look-alike): {model.num_reg_images()}/{len(names)} registered")
    attempts[-1] += f"; {line}"  # the model kept is the last entry
    CONSOLE.log(f"[yellow]SfM: {line}[/yellow]")
    if model.num_reg_images() < need:
        raise InputError(
            f"SfM poses are not the capture: {len(dropped)} photos at the ends of the path break off the orbit the "
            f"others follow, leaving {model.num_reg_images()} of {len(names)} ({need} needed)",
            path=source,
            fix="name the photos in the order they were taken, film closer with more overlap, or put non-repeating "
            "texture (a patterned cloth, newspaper) around the pot",
        )


def _registration_problem(models: Dict[int, object], total: int, need: int) -> Optional[str]:
    """None when the largest model has ``need`` images, else what went wrong."""
    best = _largest(models)
    registered = best.num_reg_images() if best is not None else 0
    if registered >= need:
        return None
    if registered == 0:
        why = "no two images share enough features"
    elif len(models) > 1:
        why = f"the views split into {len(models)} separate models"
    else:
        why = "the other images share too few features with them"
    return f"{registered} of {total} images registered ({why}); the capture needs more overlap"


CHECK_ADVICE = {
    "centre_span": "repetitive texture (tiles, panes, pipes, look-alike plants) fooled the feature matcher",
    "common_region": "the views were matched to the wrong places (repetitive texture?) or the capture does not circle one subject",
    "smooth_motion": "frames were matched to the wrong places (repetitive texture, motion blur or a cut in the video)",
    "central_points": "the views share almost no structure where they look (a bare or repetitive subject)",
}


def run_sfm(
    image_dir: Path,
    names: Sequence[str],
    work_dir: Path,
    is_video: bool,
    options: Optional[SfmOptions] = None,
    source: Optional[Path] = None,
) -> SfmResult:
    """Solve the poses of ``image_dir/<names>``: the attempts of :func:`strategies` in turn until one registers
    ``min_registered_fraction`` of the images with poses that pass :mod:`tomato_nerf.capture.pose_checks`
    (each attempt logged); InputError (naming ``source``) when none does: the failed check of the first
    attempt that registered enough images, else the first attempt's registration problem. The passing model's
    contradicted pairs decide what follows: look-alike views (:func:`_remap_without_lookalikes`), else with a near
    background the strict re-map (:func:`_refine_near_background`)."""
    import pycolmap

    options = options or SfmOptions()
    work_dir.mkdir(parents=True, exist_ok=True)
    need = max(3, int(np.ceil(options.min_registered_fraction * len(names))))
    plan = strategies(names, is_video, options) if options.pose_checks else strategies(names, is_video, _no_retries(options))
    attempts: List[str] = []
    first_report: Optional[PoseCheckReport] = None
    first_problem: Optional[str] = None
    lookalike_problem: Optional[str] = None
    for index, strategy in enumerate(plan):
        pycolmap.set_random_seed(options.seed)
        with _colmap_log(options.verbose):
            models = _attempt(strategy, image_dir, names, work_dir, options, reuse_features=index > 0)
        problem = _registration_problem(models, len(names), need)
        if problem is not None:
            first_problem = first_problem or problem
            attempts.append(f"{strategy.name}: {problem}")
            CONSOLE.log(f"[yellow]SfM attempt {index + 1} ({strategy.name}): {problem}[/yellow]")
            continue
        best = _largest(models)
        report = check_poses(best, is_video, names) if options.pose_checks else PoseCheckReport()
        first_report = first_report or report
        outcome = _outcome(best, len(names), report)
        attempts.append(f"{strategy.name}: {outcome}")
        colour = "green" if report.passed else "yellow"
        CONSOLE.log(f"[{colour}]SfM attempt {index + 1} ({strategy.name}): {outcome}[/{colour}]")
        if not report.passed:
            continue
        graph = None
        if options.pose_checks:
            graph = contradicted_pairs(work_dir / "database.db", best)
            attempts[-1] += f"; view graph: {graph.summary()}"
            if graph.lookalike:
                remapped = _remap_without_lookalikes(graph, image_dir, names, work_dir, is_video, options, attempts, need)
                if isinstance(remapped, str):
                    lookalike_problem = lookalike_problem or remapped
                    continue
                best, report = remapped
            elif options.refine_near_background and near_background_fraction(best) >= NEAR_BACKGROUND_FRACTION:
                best, report = _refine_near_background(best, report, image_dir, names, work_dir, is_video, options, attempts,
                                                       strategy.strict, source)
        _leave_out_off_path(best, report, names, need, attempts, source or image_dir)
        return SfmResult(reconstruction=best, num_images=len(names), num_models=len(models), checks=report, attempts=attempts,
                         view_graph=graph)
    if lookalike_problem is not None:
        raise InputError(
            f"SfM poses are not determined: {lookalike_problem}, also after {len(plan) - 1} retries", path=source or image_dir,
            fix="film closer so the plant fills most of the frame, with more overlap, or put non-repeating texture "
            "(a patterned cloth, newspaper) around the pot; --no-pose-checks keeps the first poses anyway",
        )
    failure = first_report.first_failure if first_report is not None else None
    if failure is None:  # no attempt registered enough images
        raise InputError(
            first_problem, path=source or image_dir,
            fix="film slower / closer, keep more frames (smaller --every) or use sharper images",
        )
    raise InputError(
        f"SfM poses are not the capture ({failure.message}; {CHECK_ADVICE[failure.name]}), "
        f"also after {len(attempts) - 1} retries ({', '.join(s.name for s in plan[1:]) or 'none'})",
        path=source or image_dir,
        fix="film closer so the plant fills most of the frame, put non-repeating texture (a patterned cloth, "
        "newspaper) around the pot, or mask the neighbours out (--masks); --no-pose-checks keeps these poses anyway",
    )


def _no_retries(options: SfmOptions) -> SfmOptions:
    return replace(options, retries=False)


def write_sparse_depth(reconstruction, scene_dir: Path, folder: str = "sparse_depth") -> Dict[str, str]:
    """One ``<folder>/<image stem>.npy`` per registered image; returns {image name: relative path}.

    Format: a float32 array of shape (K, 4), one row per SfM point seen in the image:
    ``u, v, depth, error``. ``u, v`` are pixel coordinates in ``images/`` (full resolution) with
    (0, 0) the top-left corner of the top-left pixel, i.e. pixel (row i, column j) spans
    [j, j+1) x [i, i+1) (COLMAP's and nerfstudio's convention: its ray through pixel (i, j) uses
    (j + 0.5, i + 0.5)); divide u, v by N for ``images_N``. ``depth`` is the z-depth of the point
    along the camera's optical axis (not the ray length), in the units of ``transforms.json``
    before nerfstudio's ``dataparser_scale`` (multiply by it). ``error`` is the point's mean
    reprojection error in pixels (a confidence: DS-NeRF weights by it). transforms.json names the
    file of each frame under ``sparse_depth_path``.
    """
    (scene_dir / folder).mkdir(parents=True, exist_ok=True)
    points = reconstruction.points3D
    paths: Dict[str, str] = {}
    for image in reconstruction.images.values():
        if not image.has_pose:
            continue
        cam_from_world = image.cam_from_world()
        rows = []
        for point2d in image.points2D:
            if not point2d.has_point3D():
                continue
            point = points[point2d.point3D_id]
            depth = float((cam_from_world * point.xyz)[2])
            if depth <= 0:
                continue
            rows.append((point2d.xy[0], point2d.xy[1], depth, point.error))
        relative = f"{folder}/{Path(image.name).stem}.npy"
        np.save(scene_dir / relative, np.asarray(rows, dtype=np.float32).reshape(-1, 4))
        paths[image.name] = relative
    return paths


def write_transforms(result: SfmResult, scene_dir: Path) -> Dict:
    """``colmap/sparse/0`` (the chosen model), ``transforms.json`` and ``sparse_pc.ply`` via nerfstudio."""
    from nerfstudio.process_data.colmap_utils import colmap_to_json

    model_dir = scene_dir / "colmap" / "sparse" / "0"
    model_dir.mkdir(parents=True, exist_ok=True)
    result.reconstruction.write(model_dir)
    colmap_to_json(recon_dir=model_dir, output_dir=scene_dir, ply_filename="sparse_pc.ply")
    transforms = json.loads((scene_dir / "transforms.json").read_text())
    transforms["frames"] = sorted(transforms["frames"], key=lambda frame: frame["file_path"])
    return transforms
