"""Fruit from the fruit-coloured points: open3d DBSCAN clusters, each fitted with a spheroid and kept when round.

A cluster is a fruit when, after one robust refit on the points within the inlier band of its surface, most of its
points lie on it, they surround its vertical axis (azimuth sectors), its aspect and size are a fruit's, and it is
not the piece of a bigger one (few points just outside it). Fruit that touch merge in one cluster: a cluster that
fails is split by k-means (scipy) into the number of parts that gives the most fruit, and the parts that fail are
clustered and split again, for a few rounds; a ripening-coloured part of a split, or cluster that is still no fruit
and cannot be split further, is judged once more as a sphere (:func:`~tomato_nerf.traits.spheroid.fit_sphere`: a
fruit seen only around its middle leaves the spheroid's aspect free; tried at every judgement instead, it let a
truss of touching cherries pass as one). A fruit seen from few views is sparse and falls apart at the first
radius: the points left over are clustered again with larger radii. A fruit whose colour class holds only its lit
side, or lit patches of it, gives caps: clusters that pass every test but the sectors'. Last, the free points
around each cap are judged as one (:func:`_grow_cap`). The tuned values:
:class:`~tomato_nerf.traits.options.FruitFinderOptions`.

Lengths are in units of the cloud's ``spacing``: the median distance from a point to its 8th nearest neighbour
(:func:`neighbour_spacing`), the radius DBSCAN needs to find ``min_points = 8`` neighbours on a surface.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
from jaxtyping import Float

from tomato_nerf.traits.options import FruitFinderOptions, SpheroidFitOptions, fmt_number, fmt_share
from tomato_nerf.traits.spheroid import Spheroid, fit_sphere, fit_spheroid

Context = tuple  # (fruit-coloured points of the whole colour class, their scipy cKDTree)


@dataclass(frozen=True)
class FoundFruit:
    spheroid: Spheroid
    indices: np.ndarray
    """Indices of the fruit's points in the cloud given to :func:`find_fruit`."""


def neighbour_spacing(points: Float[np.ndarray, "n 3"], sample: int = 20_000) -> float:
    """Median distance from a point to its 8th nearest neighbour (scipy cKDTree, on up to ``sample`` points)."""
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=np.float64)
    chosen = points[np.random.default_rng(0).choice(len(points), size=min(sample, len(points)), replace=False)]
    distances, _ = cKDTree(points).query(chosen, k=9)
    return float(np.median(distances[:, -1]))


def _dbscan(points: np.ndarray, eps: float) -> np.ndarray:
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    return np.asarray(cloud.cluster_dbscan(eps=float(eps), min_points=8, print_progress=False))


def _judge(points: np.ndarray, spacing: float, max_radius: float, options: FruitFinderOptions,
           fitting: SpheroidFitOptions, context: Optional[Context] = None, caps: Optional[list] = None,
           min_sectors: Optional[int] = None, sphere: bool = False) -> Optional[tuple[Spheroid, np.ndarray]]:
    """The fruit spheroid of ``points`` and the mask of its inliers, or None when they are not one round fruit.
    A cluster that passes every test but the sectors' (one side of a fruit) has its spheroid appended to ``caps``."""
    verdict, reason = judge_cluster(points, spacing, max_radius, context, min_sectors, sphere, options, fitting)
    if caps is not None and isinstance(reason, Spheroid):
        caps.append(reason)
    return verdict


def judge_cluster(points: Float[np.ndarray, "n 3"], spacing: float, max_radius: float,
                  context: Optional[Context] = None, min_sectors: Optional[int] = None, sphere: bool = False,
                  options: FruitFinderOptions = FruitFinderOptions(),
                  fitting: SpheroidFitOptions = SpheroidFitOptions()) -> tuple[Optional[tuple[Spheroid, np.ndarray]], object]:
    """:func:`_judge`'s verdict and, when it is None, the first test the cluster failed (a line, for tuning), or the
    cluster's spheroid when only the sectors' test failed (``min_sectors``, None: ``options.min_azimuth_bins``).
    ``sphere``: when the robust spheroid is no fruit's shape, a sphere is tried (for ripening colours only: on leaf
    green it turns curved leaf patches into fruit)."""
    o = options
    min_sectors = o.min_azimuth_bins if min_sectors is None else min_sectors
    fit = fit_spheroid(points, robust=False, options=fitting)  # screening: algebraic fit only
    if fit is None:
        return None, "no spheroid fit"
    if not _plausible(fit, spacing, max_radius, o, slack=o.first_fit_slack):
        return None, f"first fit implausible (radius {fit.equatorial_radius:.4f}, aspect {fit.polar_radius / fit.equatorial_radius:.2f})"
    band = _band(fit, spacing, o)
    inliers = np.abs(_radial(fit, points)) <= band
    if inliers.sum() < 10 or inliers.mean() < o.first_fit_leniency * o.min_inlier_share:
        return None, f"first fit: {inliers.mean():.2f} inliers"
    refit = fit_spheroid(points[inliers], options=fitting)  # robust, on the points on its surface
    if sphere and (refit is None or not _plausible(refit, spacing, max_radius, o)):  # a cap's aspect is ill-determined
        round_fit = fit_sphere(points[inliers], options=fitting)
        refit = round_fit if round_fit is not None and _plausible(round_fit, spacing, max_radius, o) else refit
    if refit is None:
        return None, "no robust refit"
    fit = refit
    inliers = np.abs(_radial(fit, points)) <= _band(fit, spacing, o)
    if not _plausible(fit, spacing, max_radius, o):
        return None, f"implausible (radius {fit.equatorial_radius:.4f}, aspect {fit.polar_radius / fit.equatorial_radius:.2f})"
    if inliers.mean() < o.min_inlier_share:
        return None, f"{inliers.mean():.2f} inliers"
    on = points[inliers] - fit.centre
    sectors = np.floor((np.arctan2(on[:, 1], on[:, 0]) + np.pi) / (2 * np.pi) * 8).astype(int).clip(0, 7)
    counts = np.bincount(sectors, minlength=8)
    covered = int((counts >= max(2, o.min_sector_share * len(on))).sum())
    if covered < min_sectors:
        return None, fit  # one side of a spheroid: a cap (see find_fruit)
    expected = expected_points(fit, spacing)
    if inliers.sum() < o.min_support * expected:
        return None, f"support {inliers.sum() / expected:.3f}"  # a few points on a big sphere: a curved leaf or a stem
    if context is not None:
        crowding = _crowded(fit, spacing, context, o)
        if crowding > o.max_crowding * inliers.sum():
            return None, f"crowded {crowding / inliers.sum():.2f}"  # a piece of a bigger fruit: the rest lies just outside
    return (fit, inliers), "fruit"


def expected_points(fit: Spheroid, spacing: float) -> float:
    """Points a wholly seen fruit would carry: its area over the area per point, ``pi spacing^2 / 8`` (8
    neighbours within ``spacing``); the sphere of the mean radius stands in for the spheroid."""
    return 4.0 * np.pi * fit.mean_radius**2 / (np.pi * spacing**2 / 8.0)


def _crowded(fit: Spheroid, spacing: float, context: Context, options: FruitFinderOptions) -> int:
    """Fruit-coloured points (of the whole cloud: ``context = (points, cKDTree)``) just outside the spheroid,
    between its inlier band and ``options.crowding_reach`` radii."""
    points, tree = context
    reach = options.crowding_reach * max(fit.equatorial_radius, fit.polar_radius)
    near = points[tree.query_ball_point(fit.centre, reach)]
    return int((_radial(fit, near) > _band(fit, spacing, options)).sum())


def _band(fit: Spheroid, spacing: float, options: FruitFinderOptions) -> float:
    """Inlier distance from the surface: ``options.inlier_band`` of the radius, at least ``min_band_spacings``."""
    return max(options.inlier_band * fit.equatorial_radius, options.min_band_spacings * spacing)


def _plausible(fit: Spheroid, spacing: float, max_radius: float, options: FruitFinderOptions,
               slack: float = 1.0) -> bool:
    """Size and aspect of a fruit (``slack`` widens both ranges for the rough first fit)."""
    a, c = fit.equatorial_radius, fit.polar_radius
    low, high = options.aspect_range
    smallest = options.min_radius_spacings * spacing / slack
    return smallest <= a <= max_radius * slack and low / slack <= c / a <= high * slack


def _radial(fit: Spheroid, points: np.ndarray) -> np.ndarray:
    d = points - fit.centre
    rho = np.sqrt((d[:, 0] ** 2 + d[:, 1] ** 2) / fit.equatorial_radius**2 + d[:, 2] ** 2 / fit.polar_radius**2)
    return fit.equatorial_radius * (rho - 1.0)


def _partition(points: np.ndarray, spacing: float, max_radius: float, context: Context, caps: list,
               sphere: bool = False, options: FruitFinderOptions = FruitFinderOptions(),
               fitting: SpheroidFitOptions = SpheroidFitOptions()) -> list[tuple[np.ndarray, Optional[tuple]]]:
    """Split a cluster of touching fruit: k-means (scipy, seeded) for k = 2 .. ``options.max_parts``, keeping the k
    whose parts are judged fruit most often (the smaller k on a tie). Returns each part's indices and its verdict.
    ``sphere`` (ripening colours): a part whose spheroid is no fruit's shape is judged as a sphere, as an
    unsplittable cluster is (a part is one fruit's worth of points, split already)."""
    from scipy.cluster.vq import kmeans2

    best: list[tuple[np.ndarray, Optional[tuple]]] = []
    best_score = -1
    for k in range(2, min(options.max_parts, len(points) // options.min_points) + 1):
        _, labels = kmeans2(points, k, seed=np.random.default_rng(k), minit="++")
        parts = [np.flatnonzero(labels == side) for side in range(k)]
        parts = [part for part in parts if len(part)]
        verdicts = [_judge(points[part], spacing, max_radius, options, fitting, context, caps, sphere=sphere)
                    if len(part) >= options.min_points else None for part in parts]
        score = sum(v is not None for v in verdicts)
        if score > best_score:
            best, best_score = list(zip(parts, verdicts)), score
    return best


def find_fruit(
    points: Float[np.ndarray, "n 3"],
    spacing: float,
    plant_height: float,
    progress: Optional[Callable[[int], None]] = None,
    half_sectors: Optional[int] = None,
    ripening: bool = False,
    options: FruitFinderOptions = FruitFinderOptions(),
    fitting: SpheroidFitOptions = SpheroidFitOptions(),
) -> list[FoundFruit]:
    """Fruit among ``points`` (fruit-coloured points of one colour class, plant frame: z up).

    ``spacing``: the cloud's typical distance between neighbouring points (sets DBSCAN's eps and the smallest
    fruit); ``progress(count)`` is called with the number of clusters judged so far; ``half_sectors``: a cap that
    does not grow into a whole fruit is one when its own surface reaches this many of the 8 sectors
    (``options.min_azimuth_bins_ripening`` for a colour no leaf has; None: never); ``ripening``: the points are of a
    colour no leaf has, so a cluster whose spheroid is no fruit's shape may be judged as a sphere.
    """
    o = options
    found: list[FoundFruit] = []
    max_radius = o.max_radius_of_height * plant_height
    from scipy.spatial import cKDTree

    judged = 0
    context = (points, cKDTree(points)) if len(points) else None
    free = np.ones(len(points), dtype=bool)  # not yet part of a fruit
    caps: list[Spheroid] = []  # clusters that are one side of a spheroid
    for factor in o.eps_passes:
        eps = factor * spacing
        left = np.flatnonzero(free)
        if len(left) < o.min_points:
            break
        labels = _dbscan(points[left], eps)
        queue = [(left[labels == label], 0) for label in range(labels.max() + 1 if len(labels) else 0)]
        while queue:  # (indices into points, halvings so far)
            member, splits = queue.pop()
            if len(member) < o.min_points:
                continue
            judged += 1
            if progress is not None:
                progress(judged)
            verdict = _judge(points[member], spacing, max_radius, o, fitting, context, caps)
            unsplittable = splits >= o.max_splits or len(member) < 2 * o.min_points
            if verdict is None and ripening and unsplittable:  # the last resort: a small cap fixes a sphere
                verdict = _judge(points[member], spacing, max_radius, o, fitting, context, sphere=True)
            if verdict is not None:
                fit, inliers = verdict
                found.append(FoundFruit(fit, member[inliers]))
                free[member[inliers]] = False
            elif not unsplittable:
                parts = _partition(points[member], spacing, max_radius, context, caps, ripening, o, fitting)
                for part, part_verdict in parts:
                    if part_verdict is not None:
                        fit, inliers = part_verdict
                        found.append(FoundFruit(fit, member[part][inliers]))
                        free[member[part][inliers]] = False
                    else:  # a part that is still not one fruit: cluster it again (it may have fallen apart)
                        sub = (_dbscan(points[member[part]], eps) if len(part) >= o.min_points
                               else np.zeros(0, dtype=int))
                        queue.extend((member[part][sub == k], splits + 1) for k in range(sub.max() + 1 if len(sub) else 0))
    for cap in caps:
        if any(np.linalg.norm(cap.centre - fruit.spheroid.centre) < fruit.spheroid.equatorial_radius for fruit in found):
            continue
        grown = _grow_cap(cap, points, free, spacing, max_radius, context, half_sectors, o, fitting, ripening)
        if grown is not None:
            found.append(grown)
            free[grown.indices] = False
    return found


def _grow_cap(cap: Spheroid, points: np.ndarray, free: np.ndarray, spacing: float, max_radius: float, context: Context,
              half_sectors: Optional[int], options: FruitFinderOptions, fitting: SpheroidFitOptions,
              sphere: bool = False) -> Optional[FoundFruit]:
    """A fruit seen lit on one side, or in patches, comes as caps: clusters on one side of a spheroid. Judged: the
    free points within ``options.cap_reach`` radii of the cap's centre (a cap's radius can be off by half), then,
    with ``half_sectors``, those of them on the cap's spheroid (within ``options.cap_band`` inlier bands) as a fruit
    seen from one side. Half fruit are taken only here, after every cluster had its chance to be whole: taken in
    the first passes, a fruit's half is fitted before the rest of it is clustered."""
    o = options
    reach = o.cap_reach * max(cap.equatorial_radius, cap.polar_radius)
    around = np.asarray(context[1].query_ball_point(cap.centre, reach), dtype=int)
    around = around[free[around]]
    tries = [(around, o.min_azimuth_bins)]
    if half_sectors is not None:
        on_cap = np.abs(_radial(cap, points[around])) <= o.cap_band * _band(cap, spacing, o)
        tries.append((around[on_cap], half_sectors))
    for candidates, sectors in tries:
        if len(candidates) < o.min_points:
            continue
        verdict = _judge(points[candidates], spacing, max_radius, o, fitting, context, min_sectors=sectors,
                         sphere=sphere)
        if verdict is not None:
            return FoundFruit(verdict[0], candidates[verdict[1]])
    return None


def cluster_method(options: FruitFinderOptions) -> str:
    """The clustering and the tests of ``options``, for traits.json."""
    o, n, share = options, fmt_number, fmt_share
    first, *more = o.eps_passes
    again = f", then {' and '.join(n(e) for e in more)}" if more else ""
    low, high = o.aspect_range
    return (
        f"open3d DBSCAN (eps {n(first)}{again} x the median 8th-neighbour distance on the points left over; a "
        f"cluster of >= {o.min_points} points that is not one round fruit is split by k-means into the 2-"
        f"{o.max_parts} parts that give the most fruit, up to {o.max_splits} rounds; clusters that are one side of a "
        f"spheroid are judged again with the points within {n(o.cap_reach)} of its radii, and a ripening-coloured "
        f"one as half a fruit, {o.min_azimuth_bins_ripening} of 8 sectors, on its own surface), spheroid fit "
        f"(vertical polar axis; scipy least_squares, soft-L1) per cluster; kept when >= {share(o.min_inlier_share)} "
        f"of its points lie within max({share(o.inlier_band)} of the radius, {n(o.min_band_spacings)} spacing) of "
        f"the surface, they surround the axis ({o.min_azimuth_bins} of 8 sectors) and cover >= "
        f"{share(o.min_support)} of its area at the cloud's density, fewer points just outside it (to "
        f"{n(o.crowding_reach)} radii) than {n(o.max_crowding)} x its own, aspect {n(low)}-{n(high)}, radius "
        f"{n(o.min_radius_spacings)} spacings to {share(o.max_radius_of_height)} of the plant height"
    )
