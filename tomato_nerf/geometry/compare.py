"""Compare a predicted point cloud with a reference scan, as the paper does in CloudCompare (Sec. 4):
SOR filter, optional alignment, (optionally normalized) cloud-to-cloud distances, error colours.

Python API::

    result = compare_clouds(pred_xyz, ref_xyz, CompareOptions(align="icp", units="m"))
    result.pred_to_ref.mean, result.to_dict()
    compare_files("pred.ply", "scan.ply", "out/", CompareOptions(...))  # geometry.compare_files: also writes the report
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Dict, List, Literal, Optional, Tuple, Union

import numpy as np

from tomato_nerf.errors import InputError
from tomato_nerf.geometry.alignment import AlignmentResult, AlignMethod, align
from tomato_nerf.geometry.colouring import colour_scale_max, error_colours
from tomato_nerf.geometry.distances import nearest_distances
from tomato_nerf.geometry.filtering import check_crop_box, crop_box_mask, statistical_outlier_mask
from tomato_nerf.geometry.io import validate_points
from tomato_nerf.geometry.metrics import DistanceStats, ThresholdScore, chamfer, threshold_scores
from tomato_nerf.geometry.normalization import Normalization, bounding_box_diagonal

Units = Literal["m", "cm", "mm", "unknown"]
#: Millimetres per input unit.
MM_PER_UNIT = {"m": 1000.0, "cm": 10.0, "mm": 1.0}
NORMALIZED_UNIT = "fraction of reference bbox diagonal (normalized)"

ProgressCallback = Callable[[str], None]


@dataclass(kw_only=True)
class CompareOptions:
    """How to compare (the CLI flags of ``tomato-nerf compare``)."""

    align: AlignMethod = "none"
    """Register the prediction onto the reference first: none, rigid ICP, or ICP with a scale factor."""
    units: Units = "unknown"
    """Unit of the input coordinates (after --scale); with m/cm/mm, distances are reported in mm."""
    scale: float = 1.0
    """Multiply the prediction's coordinates by this first (e.g. COLMAP clouds without metric scale)."""
    normalized: bool = False
    """Paper's mode: map both clouds by x -> (x - c) / D with c, D the centre and diagonal of the reference's
    bounding box (after alignment); distances become fractions of the reference diagonal."""
    sor_neighbors: int = 50
    """Statistical outlier removal on both clouds: neighbours per point (0 disables; paper: 50)."""
    sor_std: float = 2.0
    """SOR: drop points whose mean neighbour distance exceeds mean + sor_std * std."""
    crop_min: Optional[Tuple[float, float, float]] = None
    """Lower corner of a crop box (input coordinates, applied to both clouds before alignment)."""
    crop_max: Optional[Tuple[float, float, float]] = None
    """Upper corner of the crop box."""
    thresholds: Tuple[float, ...] = (0.01, 0.02, 0.05)
    """F-score thresholds as fractions of the reference's bounding-box diagonal."""
    thresholds_mm: Optional[Tuple[float, ...]] = None
    """F-score thresholds in mm instead (needs --units m/cm/mm)."""
    colour_max: Optional[float] = None
    """Distance shown as full red, in the reported unit; default: the colour_percentile of the distances."""
    colour_percentile: float = 95.0
    """Percentile of prediction->reference distances mapped to red when colour_max is not given."""
    min_fitness: float = 0.3
    """With alignment: fail when the fitness, the harmonic mean of the shares of predicted and of reference
    points within fitness_distance of the other cloud after alignment, is below this."""
    fitness_distance: float = 0.02
    """Inlier distance for fitness, as a fraction of the reference's bounding-box diagonal."""

    def check(self) -> None:
        """Raise InputError for inconsistent options."""
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise InputError(f"--scale must be a positive number, got {self.scale}")
        if self.sor_neighbors < 0 or self.sor_std <= 0:
            raise InputError("--sor-neighbors must be >= 0 and --sor-std > 0")
        if self.thresholds_mm is not None and self.units == "unknown":
            raise InputError("--thresholds-mm needs metric input", fix="give --units m, cm or mm")
        chosen = self.thresholds if self.thresholds_mm is None else self.thresholds_mm
        if len(chosen) == 0 or any(not (t > 0) for t in chosen):
            raise InputError(f"F-score thresholds must be positive numbers, got {list(chosen)}")
        if self.colour_max is not None and not self.colour_max > 0:
            raise InputError("--colour-max must be positive")
        if not 0 < self.colour_percentile <= 100:
            raise InputError("--colour-percentile must lie in (0, 100]")
        if not (0 <= self.min_fitness <= 1 and self.fitness_distance > 0):
            raise InputError("--min-fitness must lie in [0, 1] and --fitness-distance be positive")
        check_crop_box(self.crop_min, self.crop_max)


@dataclass
class ComparisonResult:
    """Everything a comparison measured. Distances are in ``distance_unit``; ``*_points`` in the frame they
    were compared in (reference frame, input units; normalized coordinates in normalized mode)."""

    distance_unit: str
    pred_to_ref: DistanceStats
    ref_to_pred: DistanceStats
    chamfer: float
    fscores: List[ThresholdScore]
    fitness: float
    fitness_shares: Tuple[float, float]
    fitness_threshold: float
    alignment: AlignmentResult
    user_scale: float
    normalization: Optional[Normalization]
    reference_diagonal: float
    point_counts: Dict[str, int]
    colour_max: float
    options: CompareOptions
    input_to_mm: Optional[float] = None
    pred_path: Optional[str] = None
    ref_path: Optional[str] = None
    pred_points: np.ndarray = field(default=None, repr=False)
    ref_points: np.ndarray = field(default=None, repr=False)
    pred_to_ref_distances: np.ndarray = field(default=None, repr=False)
    ref_to_pred_distances: np.ndarray = field(default=None, repr=False)

    @property
    def total_transform(self) -> np.ndarray:
        """4x4 map from the prediction file's coordinates (before --scale) to the reference frame."""
        return self.alignment.transform @ np.diag([self.user_scale, self.user_scale, self.user_scale, 1.0])

    def colours(self) -> np.ndarray:
        """Error colour of each predicted point (green low -> red at ``colour_max``)."""
        return error_colours(self.pred_to_ref_distances, self.colour_max)

    def to_dict(self) -> Dict[str, object]:
        """JSON-ready summary (no per-point arrays)."""
        alignment = self.alignment.to_dict()
        alignment["transform_from_file"] = self.total_transform.tolist()
        alignment["scale_from_file"] = self.alignment.scale * self.user_scale
        alignment["user_scale"] = self.user_scale
        normalization = None
        if self.normalization is not None:
            normalization = self.normalization.to_dict(self.input_to_mm)
            if "diagonal_mm" in normalization:  # the headline numbers back at the reference's metric scale
                normalization["pred_to_ref_mean_mm"] = self.pred_to_ref.mean * normalization["diagonal_mm"]
                normalization["pred_to_ref_std_mm"] = self.pred_to_ref.std * normalization["diagonal_mm"]
        return {
            "tool": "tomato-nerf compare",
            "pred": self.pred_path,
            "ref": self.ref_path,
            "mode": "normalized" if self.normalization is not None else "absolute",
            "distance_unit": self.distance_unit,
            "input_units": self.options.units,
            "normalization": normalization,
            "pred_to_ref": self.pred_to_ref.to_dict(),
            "ref_to_pred": self.ref_to_pred.to_dict(),
            "chamfer": self.chamfer,
            "fscore": [score.to_dict() for score in self.fscores],
            "fitness": {
                "value": self.fitness,
                "pred_share": self.fitness_shares[0],
                "ref_share": self.fitness_shares[1],
                "inlier_distance": self.fitness_threshold,
                "min_required": self.options.min_fitness if self.options.align != "none" else None,
            },
            "alignment": alignment,
            "reference_bbox_diagonal": self.reference_diagonal,
            "points": dict(self.point_counts),
            "colour_scale": {
                "max": self.colour_max,
                "rule": "given" if self.options.colour_max is not None else f"p{self.options.colour_percentile:g} of pred->ref",
            },
            "definitions": {
                "distance": "cloud-to-cloud (CloudCompare C2C): distance from each point to its nearest neighbour in the other cloud",
                "pred_to_ref": "compared = prediction, reference = scan (the paper's average distance and std)",
                "std": "population standard deviation (ddof=0)",
                "chamfer": "(mean pred->ref + mean ref->pred) / 2",
                "fscore": "precision = share of pred->ref < t, recall = share of ref->pred < t, F = 2PR/(P+R)",
                "fitness": "harmonic mean of pred_share and ref_share: the shares of predicted (reference) points "
                "within inlier_distance of the other cloud, after alignment",
            },
            "options": asdict(self.options),
        }


def _report_unit(options: CompareOptions) -> Tuple[str, Optional[float]]:
    """(unit name, mm per input unit or None)."""
    to_mm = MM_PER_UNIT.get(options.units)
    if options.normalized:
        return NORMALIZED_UNIT, to_mm
    return ("mm" if to_mm is not None else "input units"), to_mm


def _filter(points: np.ndarray, name: str, options: CompareOptions, counts: Dict[str, int], path) -> np.ndarray:
    counts[f"{name}_input"] = len(points)
    if options.crop_min is not None or options.crop_max is not None:
        points = points[crop_box_mask(points, options.crop_min, options.crop_max)]
        counts[f"{name}_after_crop"] = len(points)
        if len(points) == 0:
            raise InputError(f"no {name} points lie inside the crop box", path=path, fix="check --crop-min/--crop-max")
    points = points[statistical_outlier_mask(points, options.sor_neighbors, options.sor_std)]
    counts[f"{name}_after_sor"] = len(points)
    if len(points) == 0:
        raise InputError(f"statistical outlier removal left no {name} points", path=path)
    return points


def compare_clouds(
    pred: np.ndarray,
    ref: np.ndarray,
    options: Optional[CompareOptions] = None,
    progress: Optional[ProgressCallback] = None,
    pred_path: Optional[Union[str, Path]] = None,
    ref_path: Optional[Union[str, Path]] = None,
) -> ComparisonResult:
    """Compare two ``(N, 3)`` clouds (prediction, reference). Raises InputError on unusable input."""
    options = options or CompareOptions()
    options.check()
    step = progress or (lambda _message: None)
    pred = validate_points(pred, "prediction", path=pred_path) * options.scale
    ref = validate_points(ref, "reference", path=ref_path)
    counts: Dict[str, int] = {}

    step("filtering outliers (SOR)")
    pred = _filter(pred, "pred", options, counts, pred_path)
    ref = _filter(ref, "ref", options, counts, ref_path)
    diagonal = bounding_box_diagonal(ref)
    if not diagonal > 0:
        raise InputError("reference has zero extent (all points coincide)", path=ref_path)

    step(f"aligning ({options.align})")
    alignment = align(pred, ref, options.align, diagonal, inlier_fraction=options.fitness_distance)
    pred = alignment.apply(pred)

    step("computing cloud-to-cloud distances")
    pred_to_ref = nearest_distances(pred, ref)
    ref_to_pred = nearest_distances(ref, pred)
    fitness_threshold = options.fitness_distance * diagonal
    pred_inliers = float(np.mean(pred_to_ref <= fitness_threshold))
    ref_inliers = float(np.mean(ref_to_pred <= fitness_threshold))
    fitness = 0.0 if pred_inliers + ref_inliers == 0 else 2 * pred_inliers * ref_inliers / (pred_inliers + ref_inliers)
    if options.align != "none" and fitness < options.min_fitness:
        raise InputError(
            f"clouds could not be aligned: after {options.align}, {pred_inliers:.0%} of predicted and "
            f"{ref_inliers:.0%} of reference points lie within {options.fitness_distance:g} x reference diagonal "
            f"of the other cloud (fitness {fitness:.2f} < {options.min_fitness:g})",
            path=pred_path,
            fix="check that both files show the same object; try --scale, --align icp-scale or a crop box",
        )

    unit, to_mm = _report_unit(options)
    normalization = None
    if options.normalized:
        normalization = Normalization.from_reference(ref)
        pred, ref = normalization.apply(pred), normalization.apply(ref)
        factor = 1.0 / diagonal
    else:
        factor = to_mm if to_mm is not None else 1.0

    if options.thresholds_mm is not None:
        thresholds = [t / to_mm for t in options.thresholds_mm]  # back to input units
    else:
        thresholds = [t * diagonal for t in options.thresholds]
    scores = threshold_scores(pred_to_ref, ref_to_pred, thresholds, diagonal, factor)

    pred_to_ref, ref_to_pred = pred_to_ref * factor, ref_to_pred * factor
    pred_stats, ref_stats = DistanceStats.of(pred_to_ref), DistanceStats.of(ref_to_pred)
    return ComparisonResult(
        distance_unit=unit,
        pred_to_ref=pred_stats,
        ref_to_pred=ref_stats,
        chamfer=chamfer(pred_stats, ref_stats),
        fscores=scores,
        fitness=fitness,
        fitness_shares=(pred_inliers, ref_inliers),
        fitness_threshold=fitness_threshold * factor,
        alignment=alignment,
        user_scale=options.scale,
        normalization=normalization,
        reference_diagonal=diagonal * factor,
        point_counts=counts,
        colour_max=colour_scale_max(pred_to_ref, options.colour_max, options.colour_percentile),
        options=options,
        input_to_mm=to_mm,
        pred_path=None if pred_path is None else str(pred_path),
        ref_path=None if ref_path is None else str(ref_path),
        pred_points=pred,
        ref_points=ref,
        pred_to_ref_distances=pred_to_ref,
        ref_to_pred_distances=ref_to_pred,
    )
