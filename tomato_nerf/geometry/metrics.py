"""Summaries of nearest-neighbour distances: per-direction statistics, Chamfer distance, F-score.

Conventions (Knapitsch et al., Tanks and Temples, 2017): with d(P->R) the distances from each
predicted point to the reference and d(R->P) the reverse, at a threshold t
precision = |{d(P->R) < t}| / |P|, recall = |{d(R->P) < t}| / |R|, F = 2 P R / (P + R).
Chamfer distance here = (mean d(P->R) + mean d(R->P)) / 2 (the mean of both means, not squared).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Dict, List, Sequence

import numpy as np
from jaxtyping import Float


@dataclass(frozen=True)
class DistanceStats:
    """Statistics of one direction's distances (``std`` is the population standard deviation, ddof=0)."""

    count: int
    mean: float
    std: float
    median: float
    p90: float
    p95: float
    max: float
    rms: float

    @classmethod
    def of(cls, distances: Float[np.ndarray, " n"]) -> "DistanceStats":
        d = np.asarray(distances, dtype=np.float64)
        p50, p90, p95 = np.percentile(d, [50.0, 90.0, 95.0])
        return cls(
            count=int(d.size),
            mean=float(d.mean()),
            std=float(d.std()),
            median=float(p50),
            p90=float(p90),
            p95=float(p95),
            max=float(d.max()),
            rms=float(np.sqrt(np.mean(d * d))),
        )

    def scaled(self, factor: float) -> "DistanceStats":
        """The same statistics in another unit (every value times ``factor``)."""
        values = {k: (v if k == "count" else v * factor) for k, v in asdict(self).items()}
        return DistanceStats(**values)

    def to_dict(self) -> Dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class ThresholdScore:
    """Precision / recall / F-score at one distance threshold (``threshold`` in the reported unit)."""

    threshold: float
    threshold_fraction_of_diagonal: float
    precision: float
    recall: float
    fscore: float

    def to_dict(self) -> Dict[str, float]:
        return asdict(self)


def fscore_at(pred_to_ref: np.ndarray, ref_to_pred: np.ndarray, threshold: float) -> tuple:
    """(precision, recall, F) at ``threshold``; F = 0 when both are 0. Strict ``<`` as in Tanks and Temples."""
    precision = float(np.mean(pred_to_ref < threshold))
    recall = float(np.mean(ref_to_pred < threshold))
    fscore = 0.0 if precision + recall == 0.0 else 2.0 * precision * recall / (precision + recall)
    return precision, recall, fscore


def threshold_scores(
    pred_to_ref: np.ndarray,
    ref_to_pred: np.ndarray,
    thresholds: Sequence[float],
    diagonal: float,
    report_factor: float,
) -> List[ThresholdScore]:
    """Scores at each threshold; ``thresholds`` and ``diagonal`` share the distances' unit, which
    ``report_factor`` converts to the reported unit."""
    scores = []
    for threshold in thresholds:
        precision, recall, fscore = fscore_at(pred_to_ref, ref_to_pred, threshold)
        scores.append(
            ThresholdScore(
                threshold=float(threshold * report_factor),
                threshold_fraction_of_diagonal=float(threshold / diagonal),
                precision=precision,
                recall=recall,
                fscore=fscore,
            )
        )
    return scores


def chamfer(pred_to_ref: DistanceStats, ref_to_pred: DistanceStats) -> float:
    """Symmetric Chamfer distance = (mean d(P->R) + mean d(R->P)) / 2."""
    return 0.5 * (pred_to_ref.mean + ref_to_pred.mean)
