"""SfM steps with pycolmap (COLMAP's library; no binary, CPU SIFT): features, matching, mapping, the strategies.

Schoenberger & Frahm 2016, "Structure-from-Motion Revisited": SIFT feature extraction with one shared camera,
feature matching (sequential for video frames, exhaustive for small image sets), incremental mapping.
:mod:`tomato_nerf.capture.sfm_attempts` runs the :func:`strategies` in turn and checks each model.
"""

from __future__ import annotations

import contextlib
import shutil
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Dict, Iterator, List, Literal, Optional, Sequence

from tomato_nerf.progress import progress_bar, step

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
    first_octave: Optional[int] = None
    """SIFT's first octave: -1 (COLMAP's default) detects on the frame upsampled 2x, -2 on it upsampled 4x: small
    frames then give several times more features, which carry the weak links of an orbit (a level orbit at 224 px:
    a chain of 2-view tracks whose poses drift, against 4x the points and every view within 1 deg / 1 % at -2).
    None: -2 for frames up to ``small_frame_size`` px on the long side, else -1."""
    small_frame_size: int = 480
    guided_matching: bool = True
    """Re-match each verified pair guided by its epipolar geometry (more inliers, more accurate poses)."""
    max_reproj_error: float = 4.0
    """Observations with a reprojection error above this (px) are dropped after each bundle adjustment
    (COLMAP's filter_max_reproj_error); 2 px helps with a near background but not before one at infinity, so
    4 by default and 2 in the strict retry (:data:`STRICT_MAX_REPROJ_PX`)."""
    refine_near_background: bool = True
    """When the model shows a near background (floor, walls, neighbours), map the same matches again with the
    2 px point filter and keep that model if it passes the checks."""
    strict_remap_tries: int = 2
    """Mapper seeds the 2 px re-map tries (the first whose model passes the checks is kept): with several threads
    COLMAP's incremental mapper is not deterministic, and one try can put a jump in the camera path."""
    min_registered_fraction: float = 0.5
    """Fail when fewer than this fraction of the frames get a pose."""
    num_threads: int = -1
    """CPU threads for COLMAP (-1: all). With several threads COLMAP's incremental mapper is not deterministic; with 1
    the poses are."""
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


@contextlib.contextmanager
def colmap_log(verbose: bool) -> Iterator[None]:
    import pycolmap

    previous = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = 0 if verbose else 2
    try:
        yield
    finally:
        pycolmap.logging.minloglevel = previous


def long_side(image_dir: Path, names: Sequence[str]) -> int:
    """The first frame's long side (px); the frames of a capture share one size."""
    from PIL import Image

    with Image.open(image_dir / names[0]) as image:
        return max(image.size)


def use_affine(image_dir: Path, names: Sequence[str], options: SfmOptions) -> bool:
    if options.affine_features is not None:
        return options.affine_features
    return long_side(image_dir, names) <= options.affine_max_size


def first_octave(image_dir: Path, names: Sequence[str], options: SfmOptions) -> int:
    """SIFT's first octave (:attr:`SfmOptions.first_octave`)."""
    if options.first_octave is not None:
        return options.first_octave
    return -2 if long_side(image_dir, names) <= options.small_frame_size else -1


def extract_features(database: Path, image_dir: Path, names: Sequence[str], options: SfmOptions) -> None:
    """SIFT on the CPU, in chunks so that a progress bar can follow; one camera for all frames."""
    import pycolmap

    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = options.camera_model
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = options.num_threads
    extraction.use_gpu = False
    extraction.sift.max_num_features = options.max_num_features
    extraction.sift.first_octave = first_octave(image_dir, names, options)
    if use_affine(image_dir, names, options):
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


def match(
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


def incremental_map(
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


def map_again(image_dir: Path, names: Sequence[str], work_dir: Path, options: SfmOptions, seed: int,
               strict: bool) -> Dict[int, object]:
    """The database's current matches mapped again with mapper seed ``seed`` (COLMAP's log as the options say)."""
    import pycolmap

    pycolmap.set_random_seed(seed)
    with colmap_log(options.verbose):
        return incremental_map(work_dir / "database.db", image_dir, work_dir, len(names), replace(options, seed=seed), strict=strict)


def largest(models: Dict[int, object]):
    """The model with the most registered images, or None when there is none."""
    return max(models.values(), key=lambda r: r.num_reg_images()) if models else None


def strategies(names: Sequence[str], is_video: bool, options: SfmOptions) -> List[Strategy]:
    """The attempts in order: the default matching (sequential for video or many images, else exhaustive);
    then the other matching (an image set in file order as a sequence with the loop-closure pairs: a walk
    around the plant; a video exhaustively when it has at most ``exhaustive_max_images`` frames); then
    plain SIFT with the strict ratio test and point filter, sequential with loop closure. pycolmap's vocabulary-tree loop detection and matching need a tree file downloaded from the internet,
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


def run_strategy(
    strategy: Strategy, image_dir: Path, names: Sequence[str], work_dir: Path, options: SfmOptions, reuse_features: bool
) -> Dict[int, object]:
    """Features (those of the attempt before when ``reuse_features`` and they suit: the matches are cleared),
    matching, mapping."""
    import pycolmap

    database = work_dir / "database.db"
    if strategy.plain_features and options.affine_features is not False:
        affine_before = use_affine(image_dir, names, options)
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
        extract_features(database, image_dir, names, options)
    match(database, work_dir, names, strategy.matching, options, strategy.strict)
    return incremental_map(database, image_dir, work_dir, len(names), options, strategy.strict)
