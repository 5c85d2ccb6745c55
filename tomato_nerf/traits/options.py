"""Every tuned value of ``tomato-nerf traits``, one frozen dataclass per stage, nested in :class:`TraitsOptions`.

The stages take their options as arguments (no module constant is read at run time), traits.json writes the
options that ran and its method text is formatted from them, and a benchmark overrides one with
``dataclasses.replace``. How each value was chosen: ``benchmarks/results/notes.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Tuple


@dataclass(frozen=True)
class CloudOptions:
    """The cloud before anything is measured."""

    min_points: int = 1000
    """Fewest usable points a cloud must have: fewer hold no plant to measure."""
    outlier_neighbours: int = 20
    """Statistical outlier removal: neighbours each point's mean distance is taken over."""
    outlier_std: float = 2.0
    """Points farther than this many standard deviations are dropped: floaters would set the height."""


@dataclass(frozen=True)
class SegmentationOptions:
    """Which points may be fruit: CIELAB colour thresholds (deg for hues) and the round-surface test."""

    ripening_hue: Tuple[float, float] = (15.0, 95.0)
    """Hue range of ripening fruit (red, orange, tannish yellow): leaves and stems are never this warm."""
    ripening_min_chroma: float = 40.0
    """Chroma floor of ripening fruit: saturated warm colours only."""
    ripening_min_lightness: float = 20.0
    """L* floor of ripening fruit: the hue of near-black points is noise."""
    plant_green_hue: Tuple[float, float] = (100.0, 140.0)
    """Hue range of any plant green (leaves, stems, green fruit); green fruit by colour start at its lower end."""
    plant_green_min_chroma: float = 20.0
    """Chroma floor of plant green: greyer points have no reliable hue."""
    green_fruit_max_hue: float = 131.0
    """Upper hue of green fruit by colour: leaves and stems lie at ~127-133 deg."""
    green_fruit_min_chroma: float = 35.0
    """Chroma floor of green fruit by colour: a fruit's skin is more saturated than most leaf green."""
    green_lighter_by: float = 10.0
    """L* a green fruit (by colour) lies above the plant's median green: its skin is lighter than the leaves."""
    green_lightness_clip: Tuple[float, float] = (35.0, 55.0)
    """Bounds of that L* threshold, so a dark or bright cloud still gets a usable one."""
    default_green_lightness: float = 45.0
    """The median green's L* taken when a cloud has no plant green."""
    min_fruit_coloured: int = 30
    """Fewest fruit-coloured points for a cloud to be measured: fewer is not a plant with fruit."""
    curvature_neighbours: int = 32
    """Neighbours each point's shape operator is fitted over: fewer leave the curvatures too noisy."""
    round_min_ratio: float = 0.3
    """Smallest k2 / k1 of a round surface: a fruit curves alike both ways, a stem one way only."""


@dataclass(frozen=True)
class FruitFinderOptions:
    """DBSCAN clusters of fruit-coloured points judged as fruit by a spheroid fit; lengths in point spacings."""

    eps_passes: Tuple[float, ...] = (1.25, 2.0, 3.0)
    """DBSCAN radii, the larger ones on the points left over: a half-hidden fruit is sparse."""
    min_points: int = 30
    """Fewest points judged as a fruit: fewer do not fix a spheroid."""
    inlier_band: float = 0.15
    """A point lies on a fruit's spheroid within this share of its equatorial radius."""
    min_band_spacings: float = 0.5
    """The inlier band is at least this many spacings wide (a sparse, noisy cloud's small fruit)."""
    min_inlier_share: float = 0.8
    """Share of a cluster's points that must lie on its spheroid: a leaf patch fits loosely."""
    first_fit_leniency: float = 0.5
    """The rough algebraic first fit needs only this share of min-inlier-share (it is refitted robustly)."""
    first_fit_slack: float = 2.0
    """The rough first fit may lie this factor outside the size and aspect ranges."""
    min_azimuth_bins: int = 6
    """Azimuth sectors (of 8 round the vertical axis) a fruit's points must reach: a curved leaf is one-sided."""
    min_azimuth_bins_ripening: int = 4
    """Sectors enough for a ripening-coloured cap in the caps' pass (half a fruit): no leaf has those colours."""
    min_sector_share: float = 0.02
    """A sector counts as reached with this share of the fruit's points (and at least 2)."""
    aspect_range: Tuple[float, float] = (0.6, 1.35)
    """Polar / equatorial radius of a fruit, oblate to plum-shaped: a stem piece is longer."""
    max_radius_of_height: float = 0.1
    """Largest fruit radius as a share of the plant height."""
    min_radius_spacings: float = 1.5
    """Smallest fruit radius, in spacings: a smaller cluster is too few points to be a surface."""
    min_support: float = 0.1
    """Share of a wholly seen fruit's points a fruit must carry: a few points on a big sphere are a leaf or a stem."""
    max_crowding: float = 0.5
    """Fruit-coloured points just outside a fruit, over its own, above which it is a piece of a bigger one."""
    crowding_reach: float = 1.6
    """How far out (in radii) those points are counted: a whole fruit has only its neighbours' near sides there."""
    max_splits: int = 3
    """Rounds of k-means splitting of a cluster that is not one fruit (touching fruit)."""
    max_parts: int = 8
    """Most parts a cluster is split into at once (a truss of touching cherries)."""
    cap_reach: float = 1.5
    """The free points within this many radii of a cap are judged as its fruit: a cap's radius can be off by half."""
    cap_band: float = 2.0
    """A half fruit is the cap's points within this many inlier bands of the cap's spheroid."""


@dataclass(frozen=True)
class SpheroidFitOptions:
    """The robust spheroid / sphere fit; lengths as shares of the points' extent (a fit is the same in any unit)."""

    loss_scale: float = 0.02
    """soft-L1 scale of the radial residual: residuals beyond it weigh less, so stray points do not pull the fit."""
    max_evaluations: int = 50
    """Least-squares evaluations: the algebraic start is close already."""
    max_points: int = 2000
    """Points the robust refinement uses at most (an even subsample): more add time, not accuracy."""
    max_start_radius: float = 20.0
    """A start radius beyond this is no ellipsoid through the points (a flat patch, a line)."""


@dataclass(frozen=True)
class GreenFruitOptions:
    """Which green (leaf-coloured) candidates are fruit: sizes against the plant's ripe fruit, support, fit."""

    min_diameter_m: float = 0.015
    """Narrower green candidates are dropped (metric scenes): sunlit leaf patches form round 12-14 mm clusters."""
    of_ripe: float = 0.78
    """Green candidates narrower than this share of the ripe fruit's median diameter are dropped: one cultivar."""
    min_ripe_for_size: int = 2
    """Ripening fruit needed before their median sets that floor: one says too little."""
    well_supported: float = 0.5
    """Support (share of a whole fruit's points) from which a green candidate counts as a near-whole sphere."""
    of_ripe_well_supported: float = 0.65
    """Such a candidate is kept down to this share of the ripe median: a near-whole sphere is a fruit still growing."""
    min_support: float = 0.2
    """A green candidate under this support whose fit is loose (loose-fit) is a leaf's curl."""
    loose_fit: float = 0.06
    """Fit RMS, as a share of the radius, above which a thinly covered candidate is dropped."""


@dataclass(frozen=True)
class FieldProbeOptions:
    """Sizing on the trained density: radial lines from each fruit's centre, the skin at an optical depth."""

    surface_fraction: float = 0.12
    """Share of a head-on ray's light lost at the skin: the level whose sizes matched the tuning plants best."""
    directions: int = 256
    """Radial lines probed round each fruit (a Fibonacci sphere)."""
    steps: int = 97
    """Density samples along each line."""
    start: float = 1.6
    """The radial search starts at this share of the current radius in each direction (outside the fruit)."""
    end: float = 0.4
    """The radial search ends at this share of the current radius (inside the fruit)."""
    blocked_steps: int = 2
    """A line that reaches the skin level within this many samples is blocked (a leaf or a neighbour lies there)."""
    min_free_share: float = 0.3
    """Fewer free lines than this share: the fruit is too hidden in the field; its cloud fit stays."""
    min_skin_points: int = 20
    """Fewest skin points to refit on."""
    max_change: float = 0.35
    """A radius or centre changed by more than this share of the radius: the probe found something else."""
    rounds: int = 2
    """Refits on the field's skin points, each from the last: one more corrects a start that was far off."""


@dataclass(frozen=True)
class TrussOptions:
    """Fruit grouped into trusses by single linkage of their centres."""

    link_diameters: float = 2.0
    """Fruit within this many median fruit diameters of each other share a truss: trusses hang apart."""


@dataclass(frozen=True)
class StructureOptions:
    """The main stem, its nodes and leaves from the cloud (:mod:`tomato_nerf.traits.stem`); lengths in metres."""

    voxel: float = 0.01
    """Edge of the grid the stem graph is built on: thinner than a leaf's gap to its neighbour, wider than the
    cloud's spacing on a 7 mm stem."""
    slice_height: float = 0.02
    """Height of the slices the root is searched in."""
    stem_max_width: float = 0.05
    """A slice narrower than this holds the stem, not the pot (20 cm across) or a leaf."""
    root_search: float = 0.1
    """The stem's foot is searched within this of the pot's axis (fruit and leaves hang beside the pot)."""
    smooth_voxels: int = 5
    """The stem path is averaged over this many voxels before its length is taken (the grid's zig-zag)."""
    node_merge: float = 0.02
    """Branches leaving the stem within this arc length of each other are one organ (a petiole's base is wider
    than a voxel); leaves and trusses leave 3-9 cm apart."""
    tube_radius: float = 0.015
    """Voxels within this of the stem's path are the stem (its 4-8 mm radius and the grid's edge); an organ is
    what leaves that tube."""
    truss_fruit_share: float = 0.5
    """An organ is a truss when at least this share of its points lie on found fruit: a truss is mostly fruit, a
    leaf with a fruit of the truss above hanging among its leaflets mostly leaf."""
    min_organ_length: float = 0.05
    """An organ reaches at least this far from its node: less is the stem's own surface or a stub."""
    area_neighbours: int = 8
    """Neighbours of the leaf-area density estimate: more smooth it, fewer follow the cloud's changes in density."""
    diameter_below_head: float = 0.15
    """Where the stem diameter is registered, below the head (a grower's 15 cm)."""
    diameter_slab: float = 0.02
    """Thickness of the slice the stem's diameter is fitted in."""
    diameter_search: float = 0.02
    """Points within this of the stem's axis at that height are the stem's."""
    diameter_inlier: float = 0.0015
    """A point within this of the fitted circle is on it (the cloud's noise across the stem's surface)."""
    long_leaf: float = 0.10
    """Leaves at least this long are counted as grown leaves (``leaf_count_long``: what a grower counts)."""


@dataclass(frozen=True)
class TraitsOptions:
    """Tuned values of every stage of the trait measurement."""

    cloud: CloudOptions = field(default_factory=CloudOptions)
    """Outlier removal and the smallest usable cloud."""
    segmentation: SegmentationOptions = field(default_factory=SegmentationOptions)
    """Fruit colours (CIELAB) and round surfaces."""
    fruit: FruitFinderOptions = field(default_factory=FruitFinderOptions)
    """Clustering and judging fruit."""
    green: GreenFruitOptions = field(default_factory=GreenFruitOptions)
    """Which green candidates are fruit."""
    spheroid: SpheroidFitOptions = field(default_factory=SpheroidFitOptions)
    """The spheroid fit."""
    field_probe: FieldProbeOptions = field(default_factory=FieldProbeOptions)
    """Sizing fruit on the trained field."""
    trusses: TrussOptions = field(default_factory=TrussOptions)
    """Grouping fruit into trusses."""
    structure: StructureOptions = field(default_factory=StructureOptions)
    """The main stem, its nodes and leaves."""


def fmt_number(value: float) -> str:
    """A tuned value as the method text writes it (``%g``: 1.25, 2, 0.3)."""
    return f"{value:g}"


def fmt_share(value: float) -> str:
    """A share as a percentage, to as many digits as it has (0.15 -> '15%', 0.125 -> '12.5%')."""
    return f"{100 * value:g}%"
