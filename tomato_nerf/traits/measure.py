"""``measure_traits``: a coloured cloud -> the plant's traits (height, canopy, every fruit), in the plant frame."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np
from jaxtyping import Float

from tomato_nerf.errors import InputError
from tomato_nerf.traits.curvature import principal_curvatures
from tomato_nerf.traits.field_probe import Density, refine_spheroid
from tomato_nerf.traits.frame import PlantFrame, SceneFrame, plant_frame
from tomato_nerf.traits.fruit import FoundFruit, expected_points, find_fruit, neighbour_spacing
from tomato_nerf.traits.options import (
    FieldProbeOptions, GreenFruitOptions, SpheroidFitOptions, TraitsOptions, fmt_number, fmt_share,
)
from tomato_nerf.traits.plant_shape import PlantShape, plant_shape
from tomato_nerf.traits.ripeness import median_hue, usda_stage
from tomato_nerf.traits.segmentation import FruitColourMasks, fruit_colour_masks, round_surface_mask
from tomato_nerf.traits.spheroid import Spheroid
from tomato_nerf.traits.stem import PlantStructure, plant_structure
from tomato_nerf.traits.trusses import assign_trusses

Progress = Callable[[str], None]


@dataclass(frozen=True)
class MeasuredFruit:
    spheroid: Spheroid
    """In the plant frame (z up, ground z = 0; metres when metric)."""
    centre_cloud: Float[np.ndarray, " 3"]
    """The centre in the input cloud's coordinates."""
    hue_deg: float
    stage: str
    colour_rgb: Float[np.ndarray, " 3"]
    """Median colour of its points (sRGB in [0, 1])."""
    truss: int
    points: int
    colour_class: str
    """'ripening' or 'green': the colour segment it was found in."""
    size_source: str = "cloud"
    """'field': the spheroid refitted on the trained density (:mod:`~tomato_nerf.traits.field_probe`); 'cloud':
    fitted to the cloud's points (no run given), 'cloud (hidden / no fit / moved in the field)' when the field gave
    no fruit there (:func:`~tomato_nerf.traits.field_probe.refine_spheroid` says why)."""


@dataclass
class TraitsResult:
    shape: PlantShape
    fruit: list[MeasuredFruit]
    frame: PlantFrame
    scene: SceneFrame
    points: Float[np.ndarray, "n 3"]
    """The cloud after outlier removal, in the plant frame (for the figure)."""
    colours: Float[np.ndarray, "n 3"]
    input_points: int = 0
    spacing: float = 0.0
    fruit_coloured_points: int = 0
    notes: list[str] = field(default_factory=list)
    candidates: Optional[FruitColourMasks] = None
    """Which points could be ripening / green fruit (colour, and shape when the cloud had normals)."""
    options: TraitsOptions = field(default_factory=TraitsOptions)
    """The tuned values the traits were measured with (traits.json writes them and its method text from them)."""
    structure: Optional[PlantStructure] = None
    """The main stem, its nodes and leaves (metric clouds only: :mod:`tomato_nerf.traits.stem`)."""


def _colours01(colours: np.ndarray) -> np.ndarray:
    colours = np.asarray(colours)
    return colours.astype(np.float64) / 255.0 if colours.dtype == np.uint8 else np.clip(colours.astype(np.float64), 0, 1)


def measure_traits(
    points: Float[np.ndarray, "n 3"],
    colours: np.ndarray,
    scene: SceneFrame,
    source: str = "point cloud",
    progress: Optional[Progress] = None,
    normals: Optional[Float[np.ndarray, "n 3"]] = None,
    density: Optional[Density] = None,
    options: TraitsOptions = TraitsOptions(),
) -> TraitsResult:
    """Traits of the plant in ``points`` (cloud coordinates) with ``colours`` (uint8, or float in [0, 1]) and, when
    the cloud has them, its ``normals`` (they let green fruit be found by shape, :func:`fruit_colour_masks`). With
    the trained run's ``density`` (sigma per cloud unit at cloud points) every fruit's size is refitted on the field.
    ``options``: every tuned value of every stage.

    Raises :class:`InputError` for a cloud with too few points, without colours, or without fruit-coloured points.
    """
    from tomato_nerf.geometry.filtering import statistical_outlier_mask

    say = progress or (lambda message: None)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if colours is None:
        raise InputError("the cloud has no colours: fruit are found by colour", path=source,
                         fix="export a coloured cloud (ns-export pointcloud writes RGB)")
    finite = np.isfinite(points).all(axis=1)
    points, colours = points[finite], _colours01(colours)[finite]
    normals = None if normals is None else np.asarray(normals, dtype=np.float64).reshape(-1, 3)[finite]
    if len(points) < options.cloud.min_points:
        raise InputError(f"the cloud has {len(points)} usable points; traits need at least {options.cloud.min_points}",
                         path=source, fix="export more points (ns-export pointcloud --num-points 200000)")
    say("removing outliers")
    keep = statistical_outlier_mask(points, options.cloud.outlier_neighbours, options.cloud.outlier_std)
    cloud_points, colours = points[keep], colours[keep]
    frame = plant_frame(cloud_points, scene)
    plant = frame.apply(cloud_points)
    say("measuring the plant")
    shape = plant_shape(plant)
    spacing = neighbour_spacing(plant)
    round_surface = None
    if normals is not None:
        say("curvature from the normals")
        k1, k2 = principal_curvatures(plant, normals[keep] @ frame.rotation.T,
                                      options.segmentation.curvature_neighbours)
        round_surface = round_surface_mask(k1, k2, options.fruit.min_radius_spacings * spacing,
                                           options.fruit.max_radius_of_height * shape.height,
                                           options.segmentation.round_min_ratio)
    masks = fruit_colour_masks(colours, round_surface, options.segmentation)
    coloured = int(masks.any.sum())
    if coloured < options.segmentation.min_fruit_coloured:
        raise InputError(
            f"no fruit-coloured points ({coloured} of {len(plant)} points are red/orange/yellow or light green)",
            path=source, fix="give a coloured cloud of a plant with fruit (RGB colours, not shaded or normal-coloured)",
        )
    found: list[tuple[str, Spheroid, np.ndarray]] = []
    for name, mask in (("ripening", masks.ripening), ("green", masks.green)):
        indices = np.flatnonzero(mask)
        say(f"clustering {len(indices)} {name}-fruit-coloured points")
        ripening_found = [s for n, s, _ in found]
        for fruit in find_fruit(plant[indices], spacing, shape.height,
                                progress=lambda n, name=name: say(f"{name} fruit: {n} clusters judged"),
                                half_sectors=options.fruit.min_azimuth_bins_ripening if name == "ripening" else None,
                                ripening=name == "ripening", options=options.fruit, fitting=options.spheroid):
            if name == "green" and not green_fruit_kept(fruit.spheroid, fruit_support(fruit, spacing), ripening_found,
                                                        scene.units.metric, options.green):
                continue
            found.append((name, fruit.spheroid, indices[fruit.indices]))
    found = _without_duplicates(found)
    sources = ["cloud"] * len(found)
    if density is not None and found:
        say(f"sizing {len(found)} fruit on the trained field")
        found, sources = _refined_on_field(found, _plant_density(density, frame), options.field_probe, options.spheroid)
    centres = np.array([s.centre for _, s, _ in found]).reshape(-1, 3)
    trusses = assign_trusses(centres, np.array([2 * s.equatorial_radius for _, s, _ in found]), options.trusses)
    order = np.lexsort((centres[:, 0], centres[:, 2], trusses)) if len(found) else np.zeros(0, dtype=int)
    fruit = []
    for k in order:
        name, spheroid, members = found[k]
        hue = median_hue(colours[members])
        fruit.append(MeasuredFruit(
            spheroid=spheroid, centre_cloud=frame.to_cloud(spheroid.centre[None])[0], hue_deg=hue, stage=usda_stage(hue),
            colour_rgb=np.median(colours[members], axis=0), truss=int(trusses[k]), points=len(members), colour_class=name,
            size_source=sources[k],
        ))
    result = TraitsResult(shape, fruit, frame, scene, plant, colours, len(points), spacing, coloured, candidates=masks,
                          options=options)
    if scene.units.metric:
        say("tracing the stem and its leaves")
        result.structure = plant_structure(plant, [f.spheroid.centre for f in fruit],
                                           [f.spheroid.equatorial_radius for f in fruit], options.structure)
        if result.structure is None:
            result.notes.append("no stem found (no slice above the pot is narrower than "
                                f"{fmt_number(100 * options.structure.stem_max_width)} cm): no structure measured")
        else:
            result.notes.append("the stem and leaf traits ('structure') are a first stage, checked on synthetic plants' "
                                "true surfaces only: on a trained cloud, whose thin stem and leaves are sparse, take "
                                "them as rough")
    else:
        result.notes.append("no stem or leaf traits: their thresholds are in metres and the scene has no metric scale")
    if normals is None:
        result.notes.append("the cloud has no normals: green fruit were found by colour only, and most of a green "
                            "fruit is no lighter than its leaves (ns-export pointcloud writes the model's normals)")
    if density is None:
        result.notes.append("fruit sizes fitted to the cloud's points (no trained run given: a run's field sizes "
                            "them where the cloud's depth depends on the viewing angle)")
    elif fruit:
        on_field = sum(f.size_source == "field" for f in fruit)
        others = sorted({f.size_source for f in fruit} - {"field"})
        why = "; ".join(f"{sum(f.size_source == o for f in fruit)} {o}" for o in others)
        result.notes.append(f"{on_field} of {len(fruit)} fruit sized on the trained field" + (f", {why}" if why else ""))
    if not fruit:
        result.notes.append(f"{coloured} fruit-coloured points, but no round cluster among them: no fruit found")
    return result


def green_fruit_floor(ripening: list[Spheroid], metric: bool, well_supported: bool = False,
                      options: GreenFruitOptions = GreenFruitOptions()) -> float:
    """Smallest green fruit diameter kept: ``options.min_diameter_m`` (metric scenes; 0 otherwise), raised to
    ``of_ripe`` (``of_ripe_well_supported`` for a ``well_supported`` candidate) x the median diameter of the ripening
    fruit when at least ``min_ripe_for_size`` were found."""
    o = options
    floor = o.min_diameter_m if metric else 0.0
    if len(ripening) >= o.min_ripe_for_size:
        share = o.of_ripe_well_supported if well_supported else o.of_ripe
        floor = max(floor, share * float(np.median([2 * s.equatorial_radius for s in ripening])))
    return floor


def fruit_support(fruit: FoundFruit, spacing: float) -> float:
    """The share of a wholly seen fruit's points that a found fruit carries (its points over
    :func:`~tomato_nerf.traits.fruit.expected_points`)."""
    return len(fruit.indices) / expected_points(fruit.spheroid, spacing)


def green_fruit_kept(spheroid: Spheroid, support: float, ripening: list[Spheroid], metric: bool,
                     options: GreenFruitOptions = GreenFruitOptions()) -> bool:
    """A green (leaf-coloured) candidate is a fruit when it is no smaller than :func:`green_fruit_floor` and not a
    loose, thinly covered fit (``options.min_support``, ``options.loose_fit``)."""
    o = options
    floor = green_fruit_floor(ripening, metric, well_supported=support >= o.well_supported, options=o)
    if 2 * spheroid.equatorial_radius < floor:
        return False
    return not (support < o.min_support and spheroid.rms > o.loose_fit * spheroid.equatorial_radius)


def green_method(options: GreenFruitOptions) -> str:
    """Which green candidates ``options`` keep, for traits.json."""
    o, n, share = options, fmt_number, fmt_share
    return (
        f"green fruit kept from {n(1000 * o.min_diameter_m)} mm (metric) and from {n(o.of_ripe)} of the median "
        f"ripening fruit's diameter ({o.min_ripe_for_size} or more found; {n(o.of_ripe_well_supported)} for one "
        f"carrying {share(o.well_supported)} of a whole fruit's points), not when a loose fit (RMS over "
        f"{share(o.loose_fit)} of the radius) carries under {share(o.min_support)} of them; clusters that are not "
        "round are dropped"
    )


def _plant_density(density: Density, frame: PlantFrame) -> Density:
    """``density`` (cloud frame, per cloud unit) at plant-frame points, per plant-frame unit (``frame.scale``
    plant units per cloud unit)."""
    return lambda points: np.asarray(density(frame.to_cloud(points))) / frame.scale


def _refined_on_field(found: list[tuple[str, Spheroid, np.ndarray]], density: Density, options: FieldProbeOptions,
                      fitting: SpheroidFitOptions) -> tuple[list[tuple[str, Spheroid, np.ndarray]], list[str]]:
    """Every fruit's spheroid refitted on the field where :func:`refine_spheroid` gives one."""
    refined, sources = [], []
    for name, spheroid, members in found:
        on_field, outcome = refine_spheroid(density, spheroid, options, fitting)
        refined.append((name, on_field or spheroid, members))
        sources.append(outcome if on_field is not None else f"cloud ({outcome} in the field)")
    return refined, sources


def _without_duplicates(found: list[tuple[str, Spheroid, np.ndarray]]) -> list[tuple[str, Spheroid, np.ndarray]]:
    """One fruit where a ripening and a green segment gave overlapping spheroids (a fruit turning colour)."""
    kept: list[tuple[str, Spheroid, np.ndarray]] = []
    for item in sorted(found, key=lambda item: -len(item[2])):
        spheroid = item[1]
        if all(np.linalg.norm(spheroid.centre - other.centre) > max(spheroid.equatorial_radius, other.equatorial_radius)
               for _, other, _ in kept):
            kept.append(item)
    return kept
