"""Growth between visits: two or more traits.json of one plant registered on its stem, fruit matched across them.

Each visit's traits lie in its own plant frame: z is the height above the ground in metres, but x and y come from
that capture's SfM and turn with it. The stem's foot (traits.json ``structure.stem_base_m``) is the same point of
the plant at every visit, so each visit is moved to put it at x = y = 0; the turn about z between two visits is the
yaw that lines up most of their fruit (a fruit stays on its truss from one week to the next, and hangs up to a few
cm lower as it swells): every whole degree is tried, the one pairing most fruit within ``match_distance`` (least
summed distance on a tie) is kept, and refined by the least-squares rotation of its pairs. Fruit are paired by the
Hungarian assignment on their 3-D distance (:func:`scipy.optimize.linear_sum_assignment`), pairs farther than
``match_distance`` dropped. A fruit of one visit without a pair in the next was picked (or hidden); one of the next
without a pair in the one before is new.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from jaxtyping import Float
from scipy.optimize import linear_sum_assignment

from tomato_nerf.errors import InputError


@dataclass(frozen=True)
class GrowthOptions:
    """How visits are registered and fruit matched (metres)."""

    match_distance: float = 0.05
    """Two visits' fruit pair when their centres lie within this after registration: more than a fruit sinks as it
    swells in a week (1-2 cm), less than the gap between neighbouring fruit of a truss."""
    yaw_step_deg: float = 1.0
    """The yaw search's step."""


@dataclass
class Visit:
    """One visit's traits, moved so that the stem's foot is at x = y = 0."""

    name: str
    fruit: Float[np.ndarray, "n 3"]
    diameters_mm: Float[np.ndarray, " n"]
    stages: List[str]
    stem_length: Optional[float]
    height: Optional[float]
    leaf_count_long: Optional[int]
    truss_count: int
    days: Optional[float] = None


@dataclass
class Interval:
    """From one visit to the next."""

    yaw_deg: float
    pairs: List[Tuple[int, int]]
    """(fruit index in the earlier visit, in the later one)."""
    residual: float
    """Median distance of the paired fruit after registration (m)."""


@dataclass
class GrowthRecord:
    visits: List[Visit]
    intervals: List[Interval] = field(default_factory=list)
    tracks: List[List[Optional[int]]] = field(default_factory=list)
    """Per fruit track (one fruit followed over the visits), its index in each visit (None: not there)."""


def visit_from_traits(name: str, traits: dict) -> Visit:
    """The visit of a traits.json (``name``: where it came from, for messages)."""
    if not traits.get("units", {}).get("metric"):
        raise InputError("its lengths are in relative units: visits can only be compared in metres", path=name,
                         fix="process the capture with --marker-size or --known-length and measure it again")
    structure = traits.get("structure")
    if not structure or "stem_base_m" not in structure:
        raise InputError("no stem found (traits.json 'structure'): the visits are registered on the stem's foot",
                         path=name, fix="measure it with this version of tomato-nerf traits, on a cloud that holds the stem")
    base = np.array(structure["stem_base_m"], dtype=np.float64)
    fruit = traits.get("fruit", [])
    centres = np.array([[f["x_m"], f["y_m"], f["height_m"]] for f in fruit], dtype=np.float64).reshape(-1, 3)
    centres[:, :2] -= base[:2]
    return Visit(
        name=name, fruit=centres, diameters_mm=np.array([f["equatorial_diameter_mm"] for f in fruit], dtype=np.float64),
        stages=[f["usda_stage"] for f in fruit], stem_length=structure.get("stem_length_m"),
        height=traits.get("plant", {}).get("height_m"), leaf_count_long=structure.get("leaf_count_long"),
        truss_count=int(traits.get("truss_count", 0)),
    )


def _turned(points: np.ndarray, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return points @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T


def pair_fruit(a: np.ndarray, b: np.ndarray, gate: float) -> Tuple[List[Tuple[int, int]], float]:
    """(pairs within ``gate``, summed distance of those pairs) of the Hungarian assignment of ``a`` to ``b``."""
    if len(a) == 0 or len(b) == 0:
        return [], 0.0
    cost = np.linalg.norm(a[:, None] - b[None], axis=2)
    rows, cols = linear_sum_assignment(np.minimum(cost, 10.0 * gate))
    keep = cost[rows, cols] <= gate
    return list(zip(rows[keep].tolist(), cols[keep].tolist())), float(cost[rows, cols][keep].sum())


def register(earlier: Visit, later: Visit, options: GrowthOptions) -> Interval:
    """The yaw that turns ``later`` onto ``earlier`` and their fruit pairs (module docstring)."""
    best: Tuple[int, float, float, List[Tuple[int, int]]] = (-1, 0.0, 0.0, [])
    for yaw in np.radians(np.arange(0.0, 360.0, options.yaw_step_deg)):
        pairs, cost = pair_fruit(earlier.fruit, _turned(later.fruit, yaw), options.match_distance)
        if len(pairs) > best[0] or (len(pairs) == best[0] and cost < best[1]):
            best = (len(pairs), cost, float(yaw), pairs)
    _, _, yaw, pairs = best
    if len(pairs) >= 2:  # least-squares rotation about z of the pairs (2-D Procrustes)
        a = earlier.fruit[[i for i, _ in pairs], :2]
        b = _turned(later.fruit[[j for _, j in pairs]], yaw)[:, :2]
        yaw += math.atan2(float(np.sum(b[:, 0] * a[:, 1] - b[:, 1] * a[:, 0])), float(np.sum(b[:, 0] * a[:, 0] + b[:, 1] * a[:, 1])))
        pairs, _ = pair_fruit(earlier.fruit, _turned(later.fruit, yaw), options.match_distance)
    turned = _turned(later.fruit, yaw)
    residual = float(np.median([np.linalg.norm(earlier.fruit[i] - turned[j]) for i, j in pairs])) if pairs else float("nan")
    return Interval(yaw_deg=math.degrees(yaw) % 360.0, pairs=pairs, residual=residual)


def follow_fruit(visits: Sequence[Visit], options: GrowthOptions = GrowthOptions()) -> GrowthRecord:
    """Register every visit on the one before and chain the fruit pairs into tracks."""
    if len(visits) < 2:
        raise InputError(f"{len(visits)} visit given: growth needs two or more traits.json of the same plant",
                         fix="give the visits in the order they were made")
    record = GrowthRecord(visits=list(visits))
    tracks: List[List[Optional[int]]] = [[k] for k in range(len(visits[0].fruit))]
    for step, (earlier, later) in enumerate(zip(visits[:-1], visits[1:]), start=1):
        interval = register(earlier, later, options)
        record.intervals.append(interval)
        later.fruit = _turned(later.fruit, math.radians(interval.yaw_deg))  # into the first visit's frame
        onward = dict(interval.pairs)
        seen = set()
        for track in tracks:  # each holds one entry per visit so far
            track.append(onward.get(track[-1]) if track[-1] is not None else None)
            if track[-1] is not None:
                seen.add(track[-1])
        for k in range(len(later.fruit)):
            if k not in seen:
                tracks.append([None] * step + [k])
    record.tracks = tracks
    return record


def interval_summary(record: GrowthRecord, step: int) -> Dict[str, object]:
    """What changed from visit ``step`` to visit ``step + 1`` (metres, mm)."""
    earlier, later = record.visits[step], record.visits[step + 1]
    interval = record.intervals[step]
    increases = [float(later.diameters_mm[j] - earlier.diameters_mm[i]) for i, j in interval.pairs]

    def change(a, b):
        return None if a is None or b is None else round(float(b) - float(a), 4)

    return {
        "from": earlier.name, "to": later.name,
        "days": change(earlier.days, later.days),
        "yaw_deg": round(interval.yaw_deg, 2),
        "paired_fruit_distance_median_m": None if math.isnan(interval.residual) else round(interval.residual, 4),
        "head_growth_m": change(earlier.stem_length, later.stem_length),
        "height_change_m": change(earlier.height, later.height),
        "new_leaves_long": change(earlier.leaf_count_long, later.leaf_count_long),
        "new_trusses": later.truss_count - earlier.truss_count,
        "fruit_matched": len(interval.pairs),
        "fruit_gone": len(earlier.fruit) - len(interval.pairs),
        "fruit_new": len(later.fruit) - len(interval.pairs),
        "diameter_increase_mm_median": round(float(np.median(increases)), 2) if increases else None,
        "fruit": [{"fruit_before": i + 1, "fruit_after": j + 1,
                   "diameter_before_mm": round(float(earlier.diameters_mm[i]), 2),
                   "diameter_after_mm": round(float(later.diameters_mm[j]), 2),
                   "stage_before": earlier.stages[i], "stage_after": later.stages[j]} for i, j in interval.pairs],
    }
