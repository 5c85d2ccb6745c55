"""From frames to a training-ready scene: SfM poses, masks, sparse depth, multiscale copies.

Scene layout (nerfstudio's, plus our extras)::

    SCENE/transforms.json        OPENCV camera, OpenGL c2w per frame, mask_path, sparse_depth_path,
                                 metric_scale (with --marker-size / --known-length: the units are metres)
    SCENE/images/frame_00001.png ...           the registered frames
    SCENE/images_{2,4,8}/ masks/ masks_{2,4,8}/  multiscale copies (nerfstudio's downscale_factor)
    SCENE/sparse_pc.ply          SfM points (``ply_file_path``)
    SCENE/sparse_depth/*.npy     per-frame SfM depth (see :func:`tomato_nerf.capture.scene_writing.write_sparse_depth`)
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
from typing import Any, Dict, List, Literal, Optional, Tuple

import numpy as np
import tyro
from rich.table import Table

from tomato_nerf.capture import masks as masks_lib
from tomato_nerf.capture.blocked_views import (
    BlockedCapture, BlockedViewOptions, drop_views, refuse_unless_kept, views_to_drop,
)
from tomato_nerf.capture.frames import FrameSet
from tomato_nerf.progress import CONSOLE
from tomato_nerf.capture.pyramid import write_pyramid
from tomato_nerf.capture.scale import ScaleOptions, measure_scale, rescale_reconstruction
from tomato_nerf.capture.scene_writing import sparse_points, transforms_from_model, write_model, write_sparse_depth
from tomato_nerf.capture.sfm_attempts import run_sfm
from tomato_nerf.capture.sfm_steps import SfmOptions
from tomato_nerf.capture.sfm_masks import SfmMaskOptions
from tomato_nerf.capture.geometry_masks import GeometryMaskOptions
from tomato_nerf.capture.mask_checks import MaskCheckOptions
from tomato_nerf.capture.mask_writing import MasksRejected, write_masks
from tomato_nerf.capture.target_region import find_target_region
from tomato_nerf.capture.output_folder import RECORD_NAME
from tomato_nerf.capture.pose_checks import PoseCheckReport

MaskMethod = Literal["geometry", "sfm-colour", "plant", "none"]


@dataclass
class SceneOptions:
    """What to write besides images and poses."""

    mask_method: MaskMethod = "geometry"
    """geometry: what the cameras orbit, found by stereo and a colour vote (then sfm-colour, then plant, each
    tried when the one before fails its checks); sfm-colour: colours labelled by the SfM points near / far from
    the orbit's axis (then plant); plant: colour indices (ExG + red, Otsu); none: no masks. Masks that fail
    their checks against the SfM model are never written: process-data stops and says why."""
    masks: Optional[Path] = None
    """Folder of user masks (one single-channel image per input image, same size); overrides --mask-method."""
    mask_options: masks_lib.MaskOptions = field(default_factory=masks_lib.MaskOptions)
    sfm_mask_options: SfmMaskOptions = field(default_factory=SfmMaskOptions)
    geometry_mask_options: GeometryMaskOptions = field(default_factory=GeometryMaskOptions)
    mask_checks: tyro.conf.Suppress[MaskCheckOptions] = field(default_factory=MaskCheckOptions)
    """Bounds every mask set must meet against the SfM model (:mod:`tomato_nerf.capture.mask_checks`)."""
    pyramid: Tuple[int, ...] = (2, 4, 8)
    """Downscale factors of the images_N / masks_N copies (empty: none)."""
    sparse_depth: bool = True
    """Write per-frame SfM depth (sparse_depth/*.npy) for a depth loss."""
    blocked_views: tyro.conf.Suppress[BlockedViewOptions] = field(default_factory=BlockedViewOptions)
    """Registered views that something close to the camera fills are dropped, or the capture refused
    (:mod:`tomato_nerf.capture.blocked_views`)."""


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
    """Registered by SfM and kept (blocked views are not)."""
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
    mask_checks: str = ""
    """Whether the masks passed their checks against the SfM model, with the numbers ("": no masks)."""
    pose_checks: Optional[Dict[str, Any]] = None
    """The SfM pose checks (:meth:`tomato_nerf.capture.pose_checks.PoseCheckReport.record`)."""
    sfm_attempts: List[str] = field(default_factory=list)
    """What SfM ran, in order, one line each (:meth:`tomato_nerf.capture.sfm_attempts.Attempt.line`: a model
    ends ``(kept)`` or ``(not kept)``)."""
    view_graph: Optional[Dict[str, Any]] = None
    """Matched pairs the first passing SfM model contradicted (:class:`tomato_nerf.capture.view_graph.ViewGraphReport`:
    look-alike views, dropped before mapping again); None with --no-pose-checks."""
    frames_dropped_blocked: Dict[str, float] = field(default_factory=dict)
    """Registered views dropped because something close to the camera fills them: {frame: its SfM points over the
    median view's} (:mod:`tomato_nerf.capture.blocked_views`)."""
    frames_dropped_occluded: Dict[str, float] = field(default_factory=dict)
    """Registered views dropped because something in front of the plant covers it: {frame: its colour agreement on
    the plant over the median view's} (:mod:`tomato_nerf.capture.occluded_views`)."""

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
        registered = f"{self.images_registered} of {self.frames_kept}"
        if self.frames_dropped_blocked:
            registered += (f" ({len(self.frames_dropped_blocked)} more dropped: something close to the camera fills "
                           f"{', '.join(self.frames_dropped_blocked)})")
        if self.frames_dropped_occluded:
            registered += (f" ({len(self.frames_dropped_occluded)} more dropped: something in front of the plant "
                           f"covers it in {', '.join(self.frames_dropped_occluded)})")
        table.add_row("images registered", registered)
        table.add_row("mean reprojection error", f"{self.mean_reprojection_error_px:.3f} px")
        table.add_row("sparse points", str(self.num_sparse_points))
        table.add_row("units", self.scale_row())
        table.add_row("camera orbit radius", f"{self.camera_orbit_radius:.3f} {self.units}")
        extent = " x ".join(f"{v:.3f}" for v in self.points_extent)
        table.add_row("scene extent (points inside the orbit)", f"{extent} {self.units}")
        if len(self.sfm_attempts) > 1:
            for attempt in self.sfm_attempts:
                table.add_row("SfM attempt", attempt)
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
            if self.mask_checks:
                table.add_row("mask checks", self.mask_checks)
            if self.mask_note:
                table.add_row("mask fallback", self.mask_note)
            if self.mask_consistency is not None:
                table.add_row(
                    "mask multi-view consistency",
                    f"{self.mask_consistency:.2f} mean, {self.mask_consistency_min:.2f} worst frame "
                    "(IoU with the others' visual hull; 1 = one 3-D object)",
                )
        elif self.mask_note:
            table.add_row("masks", self.mask_note)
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


def ground_plane_record(normal: np.ndarray, offset: float) -> Dict[str, Any]:
    """transforms.json's ``ground_plane``: the floor under the target, n . p + d = 0 with n up, in the model's frame
    (the one ``ns-export --save-world-frame True`` writes clouds in: before ``applied_transform``)."""
    length = float(np.linalg.norm(normal))
    return {"normal": [float(v) / length for v in normal], "offset": float(offset) / length,
            "source": "RANSAC plane of the SfM points round the plant (target region)"}


def _leave_out(
    scene_dir: Path, occluded: Dict[str, float], registered: List[str], transforms: Dict[str, Any], reconstruction: Any,
    given: int, options: BlockedViewOptions, source: Path,
) -> Tuple[List[str], Dict[str, Any]]:
    """(registered, transforms) without the views the masks found covered (``occluded``: {frame: agreement ratio}):
    their poses leave the model on disk, their frames the scene; :class:`BlockedCapture` when too few would stay."""
    low = min(occluded.values())
    try:
        refuse_unless_kept(occluded, len(registered), given, options,
                           f"see other colours on the plant than the other views (down to {100 * low:.0f} % of the "
                           "usual agreement): something in front of the camera covers it (a neighbour's leaf or branches)")
    except BlockedCapture as refused:
        raise BlockedCapture(refused.problem, path=source, fix=refused.fix) from None
    drop_views(reconstruction, list(occluded))
    write_model(reconstruction, scene_dir)
    for name in occluded:
        (scene_dir / "images" / name).unlink(missing_ok=True)
    CONSOLE.log(f"[yellow]Dropped {len(occluded)} view(s) in which something in front of the plant covers it: "
                f"{', '.join(occluded)}[/yellow]")
    kept = [frame for frame in transforms["frames"] if Path(frame["file_path"]).name not in occluded]
    return [name for name in registered if name not in occluded], {**transforms, "frames": kept}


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
    try:
        blocked = views_to_drop(result.reconstruction, len(frames.names), scene_options.blocked_views)
    except BlockedCapture as refused:
        raise BlockedCapture(refused.problem, path=source, fix=refused.fix) from None
    if blocked:
        drop_views(result.reconstruction, list(blocked))
        CONSOLE.log(f"[yellow]Dropped {len(blocked)} view(s) that something close to the camera fills: {', '.join(blocked)}[/yellow]")
    transforms = transforms_from_model(result.reconstruction)
    metric = measure_scale(scene_dir / "images", transforms, scale_options or ScaleOptions(), point_pixels)
    if metric is not None:
        applied_scale = metric.metres_per_unit
        rescale_reconstruction(result.reconstruction, applied_scale)
        transforms = transforms_from_model(result.reconstruction)
        transforms["metric_scale"] = metric.record(applied_scale)
    write_model(result.reconstruction, scene_dir)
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
    region = find_target_region(result.reconstruction, scene_options.geometry_mask_options.region_options())
    try:
        masks = write_masks(scene_dir, registered, scene_options, user_masks, frames.size, frames.source_size,
                            result.reconstruction, region)
    except MasksRejected as rejected:
        raise MasksRejected(rejected.problem, path=source, fix=rejected.fix) from None
    if masks.left_out:
        registered, transforms = _leave_out(scene_dir, masks.left_out, registered, transforms, result.reconstruction,
                                            len(frames.names), scene_options.blocked_views, source)
    coverage = masks.coverage
    depth_paths = write_sparse_depth(result.reconstruction, scene_dir) if scene_options.sparse_depth else {}
    for frame in transforms["frames"]:
        name = Path(frame["file_path"]).name
        if coverage is not None:
            frame["mask_path"] = f"masks/{name}"
        if name in depth_paths:
            frame["sparse_depth_path"] = depth_paths[name]
    if scene_options.pyramid:
        write_pyramid(scene_dir, registered, scene_options.pyramid, "images")
        if coverage is not None:
            write_pyramid(scene_dir, registered, scene_options.pyramid, "masks", is_mask=True)
    if region is not None and region.ground is not None:
        transforms["ground_plane"] = ground_plane_record(*region.ground)
    write_json(scene_dir / "transforms.json", transforms)
    points = sparse_points(result.reconstruction)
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
        mask_checks=masks.check_row() if coverage is not None else "",
        pose_checks=result.checks.record() if result.checks.checks else None,
        sfm_attempts=[attempt.line() for attempt in result.attempts],
        view_graph=asdict(result.view_graph) if result.view_graph is not None else None,
        frames_dropped_blocked={name: round(share, 3) for name, share in blocked.items()},
        frames_dropped_occluded={name: round(share, 3) for name, share in masks.left_out.items()},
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

