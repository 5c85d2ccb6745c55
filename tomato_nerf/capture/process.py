"""From frames to a training-ready scene: SfM poses, masks, sparse depth, multiscale copies.

Scene layout (nerfstudio's, plus our extras)::

    SCENE/transforms.json        OPENCV camera, OpenGL c2w per frame, mask_path, sparse_depth_path,
                                 metric_scale (with --marker-size / --known-length: the units are metres)
    SCENE/images/frame_00001.png ...           the registered frames
    SCENE/images_{2,4,8}/ masks/ masks_{2,4,8}/  multiscale copies (nerfstudio's downscale_factor)
    SCENE/sparse_pc.ply          SfM points (``ply_file_path``)
    SCENE/sparse_depth/*.npy     per-frame SfM depth (see :func:`tomato_nerf.capture.sfm.write_sparse_depth`)
    SCENE/masks_preview.png      contact sheet of the masks
    SCENE/colmap/sparse/0/       the chosen COLMAP model
    SCENE/process_data.json      input, options and the summary below
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, List, Literal, Optional, Sequence, Tuple

import numpy as np
from rich.table import Table

from tomato_nerf.capture import masks as masks_lib
from tomato_nerf.capture.frames import FrameSet, read_frames
from tomato_nerf.progress import CONSOLE, progress_bar, step
from tomato_nerf.capture.pyramid import write_pyramid
from tomato_nerf.capture.scale import ScaleOptions, measure_scale, rescale_reconstruction
from tomato_nerf.capture.sfm import (
    NEAR_BACKGROUND_FRACTION,
    SfmOptions,
    near_background_fraction,
    run_sfm,
    write_sparse_depth,
    write_transforms,
)
from tomato_nerf.capture.sfm_masks import SfmMaskOptions, sfm_colour_classifier
from tomato_nerf.capture.geometry_masks import GeometryMaskOptions, GeometryMasker, multiview_consistency
from tomato_nerf.capture.sfm_masks import orbit_frame
from tomato_nerf.capture.target_region import TargetRegion, camera_azimuths, find_target_region
from tomato_nerf.capture.output_folder import RECORD_NAME
from tomato_nerf.capture.pose_checks import PoseCheckReport
from tomato_nerf.point_cloud_io import read_ply

MaskMethod = Literal["geometry", "sfm-colour", "plant", "none"]


@dataclass
class SceneOptions:
    """What to write besides images and poses."""

    mask_method: MaskMethod = "geometry"
    """geometry: the target is what the cameras orbit -- stereo says which pixels see a surface inside the orbit's
    central box rather than behind it, those pixels train a colour vote, parts stereo puts behind are dropped
    (:mod:`tomato_nerf.capture.geometry_masks`); before a far background the sfm-colour masks are made too and
    the set that agrees best across views is kept (a far background suits sfm-colour); without an orbit:
    sfm-colour, then plant;
    sfm-colour: colours labelled by the SfM points near / far from the orbit's axis, k-NN vote per pixel;
    plant: colour indices (ExG + red index, Otsu), the last fallback; none: no masks (ignored with --masks)."""
    masks: Optional[Path] = None
    """Folder of user masks (one single-channel image per input image, same size); overrides --mask-method."""
    mask_options: masks_lib.MaskOptions = field(default_factory=masks_lib.MaskOptions)
    sfm_mask_options: SfmMaskOptions = field(default_factory=SfmMaskOptions)
    geometry_mask_options: GeometryMaskOptions = field(default_factory=GeometryMaskOptions)
    pyramid: Tuple[int, ...] = (2, 4, 8)
    """Downscale factors of the images_N / masks_N copies (empty: none)."""
    sparse_depth: bool = True
    """Write per-frame SfM depth (sparse_depth/*.npy) for a depth loss."""


@dataclass
class ProcessSummary:
    """The numbers printed at the end and stored in process_data.json."""

    frames_decoded: int
    """Video frames decoded (images: the number of images)."""
    frames_considered: int
    """Frames looked at (video: every Nth) before blur filtering and capping."""
    frames_kept: int
    frames_dropped_blurry: int
    images_registered: int
    mean_reprojection_error_px: float
    num_sparse_points: int
    camera_orbit_radius: float
    """Mean distance of the camera centres from their centroid (metres with a metric scale, else SfM units)."""
    points_extent: List[float]
    """Size along x, y, z of the 2-98 % box of the sparse points inside the camera orbit (units as above)."""
    mask_coverage: Optional[float]
    """Mean fraction of image pixels inside the masks."""
    mask_method: str
    """How the masks were made: user, geometry, sfm-colour, plant (also as a fallback, see mask_note) or none."""
    image_size: Tuple[int, int]
    seconds: float
    metric_scale: Optional[Dict[str, Any]] = None
    """transforms.json's ``metric_scale`` (None: no scale source, the scene is in relative units)."""
    mask_coverage_range: Optional[Tuple[float, float]] = None
    """Smallest and largest per-frame mask coverage."""
    mask_consistency: Optional[float] = None
    """Mean multi-view consistency of the masks (1: they describe one 3-D object; None: no orbit model)."""
    mask_consistency_min: Optional[float] = None
    mask_note: str = ""
    """Why the mask method fell back ("" when none did)."""
    pose_checks: Optional[Dict[str, Any]] = None
    """The SfM pose checks (:meth:`tomato_nerf.capture.pose_checks.PoseCheckReport.record`)."""
    sfm_attempts: List[str] = field(default_factory=list)
    """The SfM strategies tried, in order, with why each earlier one was rejected."""
    view_graph: Optional[Dict[str, Any]] = None
    """Matched pairs the first passing SfM model contradicted (:class:`tomato_nerf.capture.view_graph.ViewGraphReport`:
    look-alike views, dropped before mapping again); None with --no-pose-checks."""

    @property
    def pose_check_rows(self) -> List[Tuple[str, str]]:
        return PoseCheckReport.from_record(self.pose_checks).rows() if self.pose_checks else []

    @property
    def units(self) -> str:
        return "m" if self.metric_scale is not None else "SfM units"

    def scale_row(self) -> str:
        """How the scene's units were found, for the summary."""
        scale = self.metric_scale
        if scale is None:
            return "relative units (no --marker-size or --known-length: sizes are not in metres)"
        sigma = "unknown" if scale["uncertainty"] is None else f"{100 * scale['uncertainty']:.2f} %"
        if scale["source"] == "known-length":
            what = f"known length {scale['known_length_m']} m in {scale['frames']} frames"
        else:
            what = (
                f"{scale['markers']} {scale['dictionary']} marker(s) of {scale['marker_size_m']} m, "
                f"{scale['observations']} corner observations in {scale['frames']} frames"
            )
        return f"metres ({what}: 1 SfM unit = {scale['applied_scale']:.5g} m, uncertainty {sigma})"

    def table(self) -> Table:
        table = Table(title="process-data summary", show_header=False)
        kept = f"{self.frames_kept} of {self.frames_considered}"
        if self.frames_decoded != self.frames_considered:
            kept += f" (every Nth of {self.frames_decoded} video frames)"
        if self.frames_dropped_blurry:
            kept += f", {self.frames_dropped_blurry} blurry dropped"
        table.add_row("frames kept", kept)
        table.add_row("images registered", f"{self.images_registered} of {self.frames_kept}")
        table.add_row("mean reprojection error", f"{self.mean_reprojection_error_px:.3f} px")
        table.add_row("sparse points", str(self.num_sparse_points))
        table.add_row("units", self.scale_row())
        table.add_row("camera orbit radius", f"{self.camera_orbit_radius:.3f} {self.units}")
        extent = " x ".join(f"{v:.3f}" for v in self.points_extent)
        table.add_row("scene extent (points inside the orbit)", f"{extent} {self.units}")
        for attempt in self.sfm_attempts[:-1]:
            table.add_row("SfM attempt not kept", attempt)
        if len(self.sfm_attempts) > 1:
            table.add_row("SfM model kept", self.sfm_attempts[-1])
        for name, text in self.pose_check_rows:
            table.add_row(name, text)
        if self.view_graph is not None:
            graph = self.view_graph
            table.add_row(
                "matched pairs consistent with the poses",
                f"{graph['pairs_checked'] - len(graph['contradicted'])} of {graph['pairs_checked']} "
                f"({100 * graph['inlier_share']:.1f} % of the matches in look-alike pairs"
                + (", dropped and mapped again)" if graph["contradicted"] else ")"),
            )
        if self.mask_coverage is not None:
            text = f"{100 * self.mask_coverage:.1f} % of pixels ({self.mask_method})"
            if self.mask_coverage_range is not None:
                low, high = self.mask_coverage_range
                text += f", per frame {100 * low:.1f}-{100 * high:.1f} %"
            table.add_row("mask coverage", text)
            if self.mask_note:
                table.add_row("mask fallback", self.mask_note)
            if self.mask_consistency is not None:
                table.add_row(
                    "mask multi-view consistency",
                    f"{self.mask_consistency:.2f} mean, {self.mask_consistency_min:.2f} worst frame "
                    "(IoU with the others' visual hull; 1 = one 3-D object)",
                )
        table.add_row("image size", f"{self.image_size[0]} x {self.image_size[1]}")
        table.add_row("time", f"{self.seconds:.1f} s")
        return table


def scene_extent(transforms: Dict[str, Any], points: np.ndarray) -> Tuple[float, List[float]]:
    """(camera orbit radius r, 2-98 % box size of the sparse points within r of the cameras' centroid).

    r is the mean distance of the camera centres from their centroid. Only points inside the orbit
    count towards the extent: a far background (sky, greenhouse walls) is triangulated at tens of r
    and would hide the size of the plant the cameras circle. All points count when fewer than 10 lie inside.
    """
    centres = np.array([np.array(f["transform_matrix"])[:3, 3] for f in transforms["frames"]])
    centroid = centres.mean(0) if len(centres) else np.zeros(3)
    radius = float(np.linalg.norm(centres - centroid, axis=1).mean()) if len(centres) else 0.0
    if len(points) == 0:
        return radius, [0.0, 0.0, 0.0]
    inside = points[np.linalg.norm(points - centroid, axis=1) < radius]
    if len(inside) >= 10:
        points = inside
    low, high = np.percentile(points, [2, 98], axis=0)
    return radius, [float(v) for v in high - low]


def validate_user_masks(mask_dir: Path, frames: FrameSet) -> Dict[str, Path]:
    """Match user masks to the frames and check each one (size, channels) before the slow steps."""
    matched = masks_lib.match_user_masks(mask_dir, frames.sources, frames.names, frames.num_candidates)
    for name in frames.names:
        masks_lib.user_mask(matched[name], frames.source_size, frames.size)
    return matched


@dataclass
class MaskReport:
    """How the masks came out (the summary's mask rows)."""

    method: str
    """user, geometry, sfm-colour, plant or none."""
    coverage: Optional[float] = None
    """Mean fraction of image pixels inside the masks."""
    coverage_range: Optional[Tuple[float, float]] = None
    """Smallest and largest per-frame coverage."""
    consistency: Optional[float] = None
    """Mean multi-view consistency (:func:`tomato_nerf.capture.geometry_masks.multiview_consistency`)."""
    consistency_min: Optional[float] = None
    note: str = ""
    """Why a fallback was taken ("" when the requested method ran)."""
    per_frame: Dict[str, Dict[str, float]] = field(default_factory=dict)
    """{frame: {"coverage", "consistency"}}."""


MaskMaker = Callable[[str, np.ndarray], np.ndarray]


def _mask_makers(
    scene_dir: Path, names: Sequence[str], options: SceneOptions, reconstruction: Optional[Any]
) -> Tuple[List[Tuple[str, MaskMaker]], str, Optional[TargetRegion]]:
    """(candidate (method, (name, image) -> mask) pairs, why a method was unavailable, the target region).

    geometry: the geometry masks; before a far background (:func:`tomato_nerf.capture.sfm.near_background_fraction`
    under :data:`~tomato_nerf.capture.sfm.NEAR_BACKGROUND_FRACTION`) also sfm-colour, and the caller keeps the
    candidate whose masks agree best across views (measured: sfm-colour 0.94 vs geometry 0.66 IoU before a
    background at infinity; with a near floor the multi-view score can prefer sfm-colour masks that hold the
    whole floor, so the geometry masks are kept alone there); sfm-colour alone falls back to plant; plant is
    the last fallback of both."""
    load = lambda name: next(read_frames(scene_dir / "images", [name]))  # noqa: E731
    candidates: List[Tuple[str, MaskMaker]] = []
    notes: List[str] = []
    region = None
    if reconstruction is not None:  # also for the consistency score of the other methods
        region = find_target_region(reconstruction, options.geometry_mask_options.region_options())
    if options.mask_method == "geometry":
        masker = None
        if region is not None:
            masker = GeometryMasker.fit(reconstruction, names, load, options.geometry_mask_options, region)
        if masker is not None:
            candidates.append(("geometry", masker.mask))
            near = near_background_fraction(reconstruction)
            if near >= NEAR_BACKGROUND_FRACTION:  # a colour vote labelled by distance alone takes the floor
                return candidates, f"near background ({100 * near:.0f} % of the SfM points 1.2-10 orbit radii out): geometry masks", region
        else:
            notes.append("geometry: " + ("no SfM model" if reconstruction is None else "the cameras orbit no central subject (or stereo found too little of it)"))
    if options.mask_method in ("geometry", "sfm-colour"):
        classifier = None
        if reconstruction is not None:
            with step("Fitting the SfM-labelled colour classifier"):
                classifier = sfm_colour_classifier(reconstruction, names, load, options.sfm_mask_options)
        if classifier is not None:
            candidates.append(("sfm-colour", lambda name, image: classifier.mask(image)))
        else:
            notes.append("sfm-colour: " + ("no SfM model" if reconstruction is None else "too few SfM points near / far from the orbit's axis"))
    note = "; ".join(notes) if options.mask_method != "plant" else ""
    if not candidates:
        if note:
            CONSOLE.log(f"[yellow]{note}; plant masks from colour indices (the last fallback) instead[/yellow]")
        candidates.append(("plant", lambda name, image: masks_lib.plant_mask(image, options.mask_options)))
    return candidates, note, region


def preview_indices(count: int, azimuths: Optional[np.ndarray] = None, tiles: int = 12) -> List[int]:
    """Which frames the contact sheet shows: evenly spaced in azimuth around the orbit when known, else in name order."""
    if count == 0:
        return []
    if azimuths is None:
        return list(range(0, count, max(1, count // tiles)))[:tiles]
    order = np.argsort(azimuths)
    return sorted(int(order[k]) for k in np.linspace(0, count, min(tiles, count), endpoint=False).astype(int))


DESCRIPTIONS = {
    "user": "Loading user masks",
    "geometry": "Computing target masks (stereo-labelled colours)",
    "sfm-colour": "Computing plant masks (SfM-labelled colours)",
    "plant": "Computing plant masks (ExG + red, Otsu)",
}


FAR_GEOMETRY_MARGIN = 0.1
"""Before a far background (the only case with two candidates) the geometry masks are kept only when they agree
across views better than the sfm-colour ones by this much. Measured on the tests' 32-view 320 px orbit as H.264
video: IoU with the truth 0.37 (geometry) against 0.93 (sfm-colour) while their multi-view consistency was 0.61
against 0.58 (images: consistency 0.58 against 0.59; IoU 0.66 against 0.94 with the one-fit vote) -- the score
alone cannot tell them apart there."""


def write_masks(
    scene_dir: Path,
    names: Sequence[str],
    options: SceneOptions,
    user_masks: Optional[Dict[str, Path]],
    frame_size: Tuple[int, int],
    source_size: Tuple[int, int],
    reconstruction: Optional[Any] = None,
) -> MaskReport:
    """``masks/<name>`` for every frame and ``masks_preview.png`` (frames from all around the orbit).

    ``reconstruction`` (the pycolmap model of the frames) enables the geometry and sfm-colour methods and the
    multi-view consistency score. With several candidate methods each writes its masks and the one whose
    masks agree best across views (:func:`tomato_nerf.capture.geometry_masks.multiview_consistency`) is kept,
    the geometry masks only by :data:`FAR_GEOMETRY_MARGIN`.
    """
    if user_masks is None and options.mask_method == "none":
        return MaskReport(method="none")
    if user_masks is not None:
        candidates = [("user", lambda name, image: masks_lib.user_mask(user_masks[name], source_size, frame_size))]
        note, region = "", None
    else:
        candidates, note, region = _mask_makers(scene_dir, names, options, reconstruction)
    reports = []
    for method, make_mask in candidates:
        folder = scene_dir / ("masks" if len(candidates) == 1 else f".masks_{method}")
        reports.append(_write_mask_folder(scene_dir, folder, names, method, make_mask, reconstruction, region))
    handicap = lambda method: FAR_GEOMETRY_MARGIN if method == "geometry" and len(reports) > 1 else 0.0  # noqa: E731
    best = max(range(len(reports)), key=lambda k: (reports[k][0].consistency or 0.0) - handicap(reports[k][0].method))
    report, folder = reports[best]
    if len(reports) > 1:
        scores = ", ".join(f"{r.method} {r.consistency:.2f}" for r, _ in reports if r.consistency is not None)
        CONSOLE.log(f"Masks: kept {report.method} (multi-view consistency {scores})")
        report.note = "; ".join(filter(None, [note, f"kept the most consistent of {scores}"]))
        for _, other in reports:
            if other != folder:
                shutil.rmtree(other)
        if (scene_dir / "masks").exists():
            shutil.rmtree(scene_dir / "masks")
        folder.rename(scene_dir / "masks")
    else:
        report.note = note
    azimuths = _azimuths(reconstruction, names)
    shown = [names[k] for k in preview_indices(len(names), azimuths)]
    masks_lib.contact_sheet(
        list(read_frames(scene_dir / "images", shown)), [masks_lib.load_mask(scene_dir / "masks" / name) for name in shown]
    ).save(scene_dir / "masks_preview.png")
    return report


def _write_mask_folder(
    scene_dir: Path, folder: Path, names: Sequence[str], method: str, make_mask: MaskMaker,
    reconstruction: Optional[Any], region: Optional[TargetRegion],
) -> Tuple[MaskReport, Path]:
    """Write one method's masks to ``folder`` and score them (coverage, multi-view consistency)."""
    folder.mkdir(exist_ok=True)
    masks: Dict[str, np.ndarray] = {}
    factor = 1
    with progress_bar() as progress:
        for name, image in progress.track(
            zip(names, read_frames(scene_dir / "images", names)), total=len(names), description=DESCRIPTIONS[method]
        ):
            mask = make_mask(name, image)
            masks_lib.save_mask(folder / name, mask)
            factor = max(1, int(np.ceil(max(mask.shape) / THUMBNAIL_SIZE)))
            masks[name] = mask[factor // 2 :: factor, factor // 2 :: factor]  # nearest downscale for the score
    coverage = {name: float(mask.mean()) for name, mask in masks.items()}
    report = MaskReport(
        method=method,
        coverage=float(np.mean(list(coverage.values()))) if coverage else 0.0,
        coverage_range=(min(coverage.values()), max(coverage.values())) if coverage else None,
        per_frame={name: {"coverage": value} for name, value in coverage.items()},
    )
    if region is not None and len(masks) >= 3:
        with step(f"Scoring the {method} masks' multi-view consistency"):
            consistency = multiview_consistency(reconstruction, masks, region, scale=factor)
        for name, value in consistency.items():
            report.per_frame[name]["consistency"] = value
        report.consistency = float(np.mean(list(consistency.values())))
        report.consistency_min = float(min(consistency.values()))
    return report, folder


THUMBNAIL_SIZE = 320
"""Masks are scored for consistency at most this many px on their long side."""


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


def process_frames(
    scene_dir: Path,
    frames: FrameSet,
    is_video: bool,
    sfm_options: SfmOptions,
    scene_options: SceneOptions,
    record: Dict[str, Any],
    start_time: float,
    scale_options: Optional[ScaleOptions] = None,
    point_pixels: Optional[Dict[str, np.ndarray]] = None,
) -> ProcessSummary:
    """Everything after the frames are in ``scene_dir/images``: poses, metric scale, masks, depth, pyramid,
    record. ``point_pixels``: the resolved --known-length-points (:func:`tomato_nerf.capture.scale.resolve_point_pairs`).

    With a scale source the SfM model itself is rescaled to metres before transforms.json, sparse_pc.ply,
    the sparse depth and colmap/sparse/0 are written, so every file agrees (``metric_scale.applied_scale``).
    """
    user_masks = None
    if scene_options.masks is not None:
        user_masks = validate_user_masks(scene_options.masks, frames)
    source = Path(record["source"]["data"])
    result = run_sfm(scene_dir / "images", frames.names, scene_dir / "colmap", is_video, sfm_options, source)
    transforms = write_transforms(result, scene_dir)
    metric = measure_scale(scene_dir / "images", transforms, scale_options or ScaleOptions(), point_pixels)
    if metric is not None:
        applied_scale = metric.metres_per_unit
        rescale_reconstruction(result.reconstruction, applied_scale)
        transforms = write_transforms(result, scene_dir)
        transforms["metric_scale"] = metric.record(applied_scale)
    for leftover in ("database.db", "loop_pairs.txt", "models"):  # keep only colmap/sparse/0
        path = scene_dir / "colmap" / leftover
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)
    registered = [Path(frame["file_path"]).name for frame in transforms["frames"]]
    for name in set(frames.names) - set(registered):
        (scene_dir / "images" / name).unlink()
    sources = dict(zip(frames.names, frames.sources))
    masks = write_masks(
        scene_dir, registered, scene_options, user_masks, frames.size, frames.source_size, result.reconstruction
    )
    coverage = masks.coverage
    depth_paths = write_sparse_depth(result.reconstruction, scene_dir) if scene_options.sparse_depth else {}
    for frame in transforms["frames"]:
        name = Path(frame["file_path"]).name
        frame.pop("colmap_im_id", None)
        if coverage is not None:
            frame["mask_path"] = f"masks/{name}"
        if name in depth_paths:
            frame["sparse_depth_path"] = depth_paths[name]
    if scene_options.pyramid:
        write_pyramid(scene_dir, registered, scene_options.pyramid, "images")
        if coverage is not None:
            write_pyramid(scene_dir, registered, scene_options.pyramid, "masks", is_mask=True)
    write_json(scene_dir / "transforms.json", transforms)
    points = read_ply(scene_dir / "sparse_pc.ply").points  # nerfstudio writes it as ASCII
    radius, extent = scene_extent(transforms, points)
    summary = ProcessSummary(
        frames_decoded=frames.num_source_frames,
        frames_considered=frames.num_candidates,
        frames_kept=len(frames.names),
        frames_dropped_blurry=frames.dropped_blurry,
        images_registered=len(registered),
        mean_reprojection_error_px=result.mean_reprojection_error,
        num_sparse_points=len(points),
        camera_orbit_radius=radius,
        points_extent=extent,
        mask_coverage=coverage,
        mask_method=masks.method,
        image_size=frames.size,
        seconds=time.perf_counter() - start_time,
        metric_scale=transforms.get("metric_scale"),
        mask_coverage_range=masks.coverage_range,
        mask_consistency=masks.consistency,
        mask_consistency_min=masks.consistency_min,
        mask_note=masks.note,
        pose_checks=result.checks.record() if result.checks.checks else None,
        sfm_attempts=list(result.attempts),
        view_graph=asdict(result.view_graph) if result.view_graph is not None else None,
    )
    record.update(
        summary=asdict(summary), frames={name: sources[name] for name in registered}, masks_per_frame=masks.per_frame
    )
    write_json(scene_dir / RECORD_NAME, record)
    return summary


def write_json(path: Path, content: Dict[str, Any]) -> None:
    path.write_text(json.dumps(content, indent=2, default=_json_default))


def _json_default(value: Any) -> Any:
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"not JSON serialisable: {type(value)}")


def print_summary(summary: ProcessSummary, output_dir: Path) -> None:
    CONSOLE.print(summary.table())
    CONSOLE.print(f"[bold green]Scene written to {output_dir}[/bold green]  (train: ns-train <method> --data {output_dir})")

