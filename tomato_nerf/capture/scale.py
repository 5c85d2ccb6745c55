"""Metric scale for a scene whose poses came from SfM (which knows no metres): from square markers of known
size, or from one known length between two points picked in the frames.

Markers: every marker seen in >= 2 registered frames has its 4 corners triangulated from all frames that see
it (:func:`tomato_nerf.capture.triangulation.triangulate`), observations off by more than
``max_reprojection_px`` are dropped; each of its 4 edges gives a scale ``marker_size / |X_c - X_c+1|``, and
metres_per_unit s is the median over all edges of all markers. Its relative uncertainty combines the edges'
robust spread and the frames' (both as standard errors of s, added in quadrature):

    spread = 1.4826 MAD(edge scales) / s,    sigma_edges = 1.2533 spread / sqrt(#edges)
    sigma_frames = leave-one-frame-out jackknife standard error of s, relative
    uncertainty = sqrt(sigma_edges^2 + sigma_frames^2)

process-data then rescales the SfM model by s (:func:`rescale_reconstruction`) before it writes
transforms.json, sparse_pc.ply and the sparse depth, so the scene's units are metres: transforms.json's
``metric_scale`` says ``metres_per_unit: 1.0`` and keeps the factor applied as ``applied_scale``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from tomato_nerf.capture.markers import MarkerDictionary, detect_markers, marker_detector
from tomato_nerf.capture.triangulation import (
    OPENCV_TO_COLMAP_PX,
    FrameCamera,
    frame_cameras,
    normalised_residuals,
    triangulate,
    triangulate_normalised,
)
from tomato_nerf.errors import InputError
from tomato_nerf.progress import CONSOLE, progress_bar

PointPair = Tuple[str, float, float, float, float]
"""(frame name, P's column, P's row, Q's column, Q's row) in that frame's pixels."""

MarkerObservations = Dict[int, Dict[str, np.ndarray]]
"""{marker id: {frame name: its 4 corners (COLMAP pixel convention)}}."""


@dataclass
class ScaleOptions:
    """Where metres come from (at most one source; none: the scene stays in SfM's relative units)."""

    marker_size: Optional[float] = None
    """Side of the markers' outer black square in metres (e.g. 0.10): turns on the marker scale."""
    marker_dictionary: MarkerDictionary = "DICT_4X4_50"
    """cv2.aruco dictionary of the printed markers (DICT_APRILTAG_36h11 for AprilTags)."""
    known_length: Optional[float] = None
    """Metres between two points P and Q that --known-length-points picks in >= 2 frames."""
    known_length_points: Tuple[PointPair, ...] = ()
    """NAME PX PY QX QY per frame: P and Q as (column, row) pixels, as an image viewer shows them, in that
    image: a source image's file name and its pixels, or (video) a frame name of the scene's images/ and its pixels."""
    max_spread: float = 0.05
    """Refuse markers whose sizes disagree by more than this (relative robust spread of their edges)."""
    max_reprojection_px: float = 3.0
    """Drop a corner's observation whose reprojection error after triangulation exceeds this."""

    def check(self) -> None:
        """One line per inconsistent flag, before any slow step."""
        if self.marker_size is not None and not self.marker_size > 0:
            raise InputError(
                f"--marker-size must be > 0 metres, got {self.marker_size}",
                fix="give the side of the marker's black square in metres, e.g. --marker-size 0.10",
            )
        if self.known_length is not None and not self.known_length > 0:
            raise InputError(f"--known-length must be > 0 metres, got {self.known_length}", fix="give the distance in metres")
        if (self.known_length is None) != (not self.known_length_points):
            raise InputError(
                "--known-length and --known-length-points go together",
                fix="give the length in metres and P, Q in >= 2 frames: --known-length-points NAME PX PY QX QY ...",
            )
        if self.known_length is not None and self.marker_size is not None:
            raise InputError("--marker-size and --known-length both set a scale", fix="give one of them")
        names = [pair[0] for pair in self.known_length_points]
        if self.known_length is not None and len(set(names)) < 2:
            raise InputError(
                f"--known-length-points names {len(set(names))} frame(s); a point needs >= 2 views",
                fix="pick P and Q in at least two frames (three give an uncertainty)",
            )
        if len(set(names)) != len(names):
            raise InputError("--known-length-points names a frame twice", fix="give each frame once")

    @property
    def enabled(self) -> bool:
        return self.marker_size is not None or self.known_length is not None

    @property
    def source(self) -> str:
        if self.known_length is not None:
            return "known-length"
        return "apriltag" if "APRILTAG" in self.marker_dictionary else "aruco"


@dataclass
class MetricScale:
    """The scale found: metres per unit of the SfM poses, and how sure it is."""

    metres_per_unit: float
    uncertainty: Optional[float]
    """Relative 1-sigma of metres_per_unit (None: too few views to tell)."""
    source: str
    markers: int
    """Markers used (known-length: 0)."""
    observations: int
    """Corner (or point) observations used."""
    spread: float
    """Relative robust spread of the edge scales (known-length: 0)."""
    details: Dict[str, Any]

    def record(self, applied_scale: float) -> Dict[str, Any]:
        """transforms.json's ``metric_scale`` after the poses were multiplied by ``applied_scale``."""
        return {
            "metres_per_unit": self.metres_per_unit / applied_scale,
            "uncertainty": self.uncertainty,
            "source": self.source,
            "markers": self.markers,
            "observations": self.observations,
            "applied_scale": applied_scale,
            "spread": self.spread,
            **self.details,
        }


def resolve_point_pairs(
    pairs: Sequence[PointPair], names: Sequence[str], sources: Sequence[str], size: Tuple[int, int],
    source_size: Tuple[int, int],
) -> Dict[str, np.ndarray]:
    """{scene frame name: [[P], [Q]] in its COLMAP-convention pixels} for --known-length-points: a source
    image's name maps to its frame and its pixels are resized with the frame; otherwise a frame's own name
    (``frame_00012.png`` of a previous run's images/, e.g. for a video) is taken with its pixels."""
    by_source = {Path(source).name: name for source, name in zip(sources, names)}
    ratio = np.array(size, dtype=np.float64) / np.array(source_size, dtype=np.float64)
    resolved = {}
    for name, px, py, qx, qy in pairs:
        pixels = np.array([[px, py], [qx, qy]], dtype=np.float64) + OPENCV_TO_COLMAP_PX
        if name in by_source:  # the user's own image first: a source may share a frame's name, not its pixels
            resolved[by_source[name]] = pixels * ratio
        elif name in names:
            resolved[name] = pixels
        else:
            raise InputError(
                f"--known-length-points: no frame or source image called {name}",
                fix="name a file of the input folder or a frame of the scene's images/ (not one dropped as blurry "
                "or by --max-frames)",
            )
    return resolved


def rescale_reconstruction(reconstruction: Any, factor: float) -> None:
    """Multiply the pycolmap model's point coordinates and camera translations by ``factor`` (in place)."""
    import pycolmap

    reconstruction.transform(pycolmap.Sim3d(float(factor), pycolmap.Rotation3d(), np.zeros(3)))


def detect_in_frames(
    image_dir: Path, cameras: Dict[str, FrameCamera], dictionary: MarkerDictionary
) -> MarkerObservations:
    """Markers in every posed frame of ``image_dir``."""
    from PIL import Image

    detector = marker_detector(dictionary)
    observations: MarkerObservations = {}
    with progress_bar() as progress:
        for name in progress.track(sorted(cameras), description=f"Finding {dictionary} markers"):
            with Image.open(image_dir / name) as image:
                found = detect_markers(detector, np.asarray(image.convert("RGB")), cameras[name])
            for marker_id, corners in found.items():
                observations.setdefault(marker_id, {})[name] = corners
    return observations


@dataclass
class _MarkerViews:
    """One marker in the frames that see it: their [R | t], its corners undistorted, their focal lengths."""

    names: List[str]
    projections: np.ndarray  # (v, 3, 4)
    corners: np.ndarray  # (v, 4, 2) normalised
    focal: np.ndarray  # (v,)

    @staticmethod
    def of(views: Dict[str, np.ndarray], cameras: Dict[str, FrameCamera]) -> "_MarkerViews":
        names = sorted(views)
        return _MarkerViews(
            names,
            np.array([cameras[name].cam_from_world for name in names]),
            np.array([cameras[name].normalised(views[name]) for name in names]),
            np.array([np.sqrt(cameras[name].intrinsics[0, 0] * cameras[name].intrinsics[1, 1]) for name in names]),
        )

    def edges(self, keep: np.ndarray, max_error_px: float) -> Tuple[Optional[np.ndarray], int]:
        """(the 4 side lengths from the views in ``keep``, observations used); (None, 0) when a corner is left
        with < 2 views within ``max_error_px`` of its triangulated point."""
        corners, used = [], 0
        for corner in range(4):
            projections, observed, focal = self.projections[keep], self.corners[keep, corner], self.focal[keep]
            if len(projections) < 2:
                return None, 0
            point = triangulate_normalised(projections, observed)
            good = normalised_residuals(projections, observed, point) * focal <= max_error_px
            if good.sum() < 2:
                return None, 0
            if not good.all():
                point = triangulate_normalised(projections[good], observed[good])
            corners.append(point)
            used += int(good.sum())
        corners = np.asarray(corners)
        return np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1), used


def _edge_scales(
    markers: Dict[int, _MarkerViews], marker_size: float, max_error_px: float, left_out: Optional[str] = None
) -> Tuple[Dict[int, np.ndarray], int]:
    """({marker id: its 4 edge scales in metres per unit}, observations used), without frame ``left_out``."""
    scales, used = {}, 0
    for marker_id, views in markers.items():
        keep = np.array([name != left_out for name in views.names])
        edges, kept = views.edges(keep, max_error_px)
        if edges is not None and np.all(edges > 0):
            scales[marker_id] = marker_size / edges
            used += kept
    return scales, used


def marker_scale(
    observations: MarkerObservations, cameras: Dict[str, FrameCamera], options: ScaleOptions
) -> MetricScale:
    """Metres per unit from detected markers (module docstring); InputError for none, too few views,
    or markers that disagree."""
    assert options.marker_size is not None
    what = f"{options.marker_dictionary} marker"
    if not observations:
        raise InputError(
            f"--marker-size: no {what} found in any of the {len(cameras)} registered frames",
            fix="check --marker-dictionary, film the marker flat, sharp and larger in the frame, or drop --marker-size",
        )
    usable = {m: _MarkerViews.of(views, cameras) for m, views in observations.items() if len(views) >= 2}
    if not usable:
        listed = ", ".join(f"{m} in {next(iter(observations[m]))}" for m in sorted(observations))
        raise InputError(
            f"--marker-size: each {what} was found in only one registered frame ({listed}); triangulating needs >= 2",
            fix="film the marker from several viewpoints (keep it in view longer)",
        )
    scales, used = _edge_scales(usable, options.marker_size, options.max_reprojection_px)
    if not scales:
        raise InputError(
            f"--marker-size: the {what} corners do not agree with the SfM poses (reprojection > "
            f"{options.max_reprojection_px} px in all but one frame)",
            fix="check that the marker does not move during the capture",
        )
    ignored = sorted(set(observations) - set(scales))
    if ignored:
        CONSOLE.log(f"[yellow]Markers {ignored} ignored: seen in one frame, or their corners disagree with the poses[/yellow]")
    edges = np.concatenate(list(scales.values()))
    scale = float(np.median(edges))
    spread = float(1.4826 * np.median(np.abs(edges - scale)) / scale)
    per_marker = {marker_id: float(np.median(values)) for marker_id, values in scales.items()}
    marker_spread = (max(per_marker.values()) - min(per_marker.values())) / scale
    if max(spread, marker_spread) > options.max_spread:
        sizes = ", ".join(f"marker {m} measures {options.marker_size * scale / s:.3f} m" for m, s in sorted(per_marker.items()))
        raise InputError(
            f"--marker-size: the markers' edges disagree by {100 * max(spread, marker_spread):.1f} % "
            f"(> {100 * options.max_spread:.0f} %; at the median scale {sizes})",
            fix=f"print every marker at {options.marker_size} m, keep them flat and still, or cover the odd one",
        )
    frames = sorted({name for views in usable.values() for name in views.names})
    replicates = []  # the median edge scale with each frame left out in turn
    for left_out in frames:
        reduced, _ = _edge_scales(usable, options.marker_size, options.max_reprojection_px, left_out)
        if reduced:
            replicates.append(float(np.median(np.concatenate(list(reduced.values())))))
    sigma_frames = _jackknife_sigma(replicates) / scale if len(replicates) >= 2 else 0.0
    sigma_edges = 1.2533 * spread / np.sqrt(len(edges))
    return MetricScale(
        metres_per_unit=scale,
        uncertainty=float(np.hypot(sigma_edges, sigma_frames)),
        source=options.source,
        markers=len(scales),
        observations=used,
        spread=spread,
        details={
            "marker_size_m": options.marker_size,
            "dictionary": options.marker_dictionary,
            "marker_ids": sorted(int(m) for m in scales),
            "frames": len(frames),
        },
    )


def _jackknife_sigma(replicates: Sequence[float]) -> float:
    """sqrt((n - 1) / n sum (theta_i - mean)^2): the jackknife standard error."""
    values = np.asarray(replicates)
    return float(np.sqrt((len(values) - 1) / len(values) * np.sum((values - values.mean()) ** 2)))


def known_length_scale(
    pixels: Dict[str, np.ndarray], cameras: Dict[str, FrameCamera], options: ScaleOptions
) -> MetricScale:
    """Metres per unit from |P - Q| = known_length, P and Q triangulated from the frames they were picked in;
    with >= 3 frames the uncertainty is the leave-one-frame-out jackknife."""
    assert options.known_length is not None
    missing = sorted(set(pixels) - set(cameras))
    if missing:
        raise InputError(
            f"--known-length-points: frame {missing[0]} got no SfM pose", fix="pick the points in registered frames"
        )

    def scale_from(names: Sequence[str]) -> float:
        cams = [cameras[name] for name in names]
        ends = [triangulate(cams, np.array([pixels[name][k] for name in names])) for k in (0, 1)]
        length = float(np.linalg.norm(ends[0] - ends[1]))
        if not length > 0:
            raise InputError("--known-length-points: P and Q triangulate to one point", fix="pick two distinct points")
        return options.known_length / length

    names = sorted(pixels)
    scale = scale_from(names)
    replicates = [scale_from([n for n in names if n != out]) for out in names] if len(names) >= 3 else []
    return MetricScale(
        metres_per_unit=scale,
        uncertainty=_jackknife_sigma(replicates) / scale if replicates else None,
        source="known-length",
        markers=0,
        observations=2 * len(names),
        spread=0.0,
        details={"known_length_m": options.known_length, "frames": len(names)},
    )


def measure_scale(
    image_dir: Path,
    transforms: Dict[str, Any],
    options: ScaleOptions,
    point_pixels: Optional[Dict[str, np.ndarray]] = None,
) -> Optional[MetricScale]:
    """The scene's scale from ``options``' source, on the posed frames of ``transforms`` (nerfstudio's
    transforms.json dict) in ``image_dir``; None when no source is set. ``point_pixels``: the resolved
    --known-length-points (:func:`resolve_point_pairs`)."""
    if not options.enabled:
        return None
    cameras = frame_cameras(transforms)
    if options.known_length is not None:
        if point_pixels is None:
            point_pixels = resolve_point_pairs(options.known_length_points, list(cameras), [], (1, 1), (1, 1))
        return known_length_scale(point_pixels, cameras, options)
    return marker_scale(detect_in_frames(image_dir, cameras, options.marker_dictionary), cameras, options)
