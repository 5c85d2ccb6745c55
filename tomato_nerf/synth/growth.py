"""A tomato plant at an age: the same seed at a later age keeps its older organs and adds new ones (``synth --age``).

Every organ draws its shape from its own generator (``default_rng([seed, kind, organ, index])``), so what an organ
looks like does not depend on how many organs came after it; only its age sets its size and colour:

- node k (a leaf) appears at ``k * plastochron_days`` after the first one (age 0); the internode below it
  reaches its length L_k over ``internode_days``, so node heights are
  z_0 = soil + ``first_node_height``, z_{k+1} = z_k + L_k * s((A - (k+1) p) / internode_days), with A the age,
  p the plastochron and s the smoothstep 3x^2 - 2x^3 on [0, 1];
- a leaf grows to its full size over ``leaf_days`` (length x s(age / leaf_days), from ``min_leaf_fraction``);
- truss m leaves the stem above leaf ``first_truss_leaf + m * leaves_per_truss``; its fruit set
  ``fruit_set_days`` after it appears (the distal ones a day apart), grow to their full radius over
  ``fruit_growth_days`` (from a tenth of it), turn orange at ``breaker_days`` and red at ``red_days`` after set,
  and are picked at ``harvest_days``. Fruit are placed once, at their full size, so that a fruit hangs at the
  same pedicel at every age (it grows downwards from the pedicel's end).

Head growth follows: 7 / p internodes a week of L = 6-9 cm (22 cm a week at p = 2.3 days, as greenhouse
tomatoes grow in summer).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tomato_nerf.synth.plant import (
    KINDS, POT_HEIGHT, RIPENESS, SOIL_BELOW_RIM, ROLE_MAIN_STEM, Fruit, Plant, PlantBuilder, PlantKind, assemble_plant,
    compound_leaf, fruit_truss, stem_path,
)
from tomato_nerf.synth.structure import StemStructure, TrussNode

ORGAN_STEM, ORGAN_LEAF, ORGAN_TRUSS, ORGAN_FRUIT, ORGAN_INTERNODE = 0, 1, 2, 3, 4


@dataclass(frozen=True)
class GrowthParameters:
    """How a plant grows (days, metres); typical of greenhouse tomato, not fitted to any data set."""

    plastochron_days: float = 2.3
    """Days between two leaves (about three a week)."""
    internode: tuple[float, float] = (0.06, 0.09)
    """Range of an internode's full length."""
    internode_days: float = 7.0
    """Days an internode takes to reach its length after the node above it appears."""
    first_node_height: float = 0.10
    """Height of the first leaf node above the soil."""
    head_length: float = 0.03
    """The growing tip above the youngest node."""
    leaf_days: float = 12.0
    """Days a leaf takes to reach its full size."""
    min_leaf_fraction: float = 0.15
    """A new leaf's size as a share of its full size."""
    first_truss_leaf: int = 6
    """The first truss leaves the stem above this leaf (0 = the lowest)."""
    leaves_per_truss: int = 3
    """Leaves between one truss and the next."""
    fruit_set_days: float = 7.0
    """Days from a truss's appearance to its first fruit set (flowering)."""
    fruit_growth_days: float = 40.0
    breaker_days: float = 45.0
    red_days: float = 52.0
    harvest_days: float = 60.0
    stem_radius: tuple[float, float] = (0.0075, 0.0035)
    """The stem's radius at the soil and at the head."""


def smoothstep(x: np.ndarray) -> np.ndarray:
    """s(x) = 3x^2 - 2x^3 on x clipped to [0, 1]."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _organ_rng(seed: int, kind: str, organ: int, *index: int) -> np.random.Generator:
    return np.random.default_rng([seed, list(KINDS).index(kind), organ, *index])


def _fruit_per_truss(kind: str) -> tuple[int, int]:
    """The kind's fruit count over its truss count, as a per-truss range."""
    params = KINDS[kind]
    return max(1, round(params.fruit_count[0] / params.trusses[1])), round(params.fruit_count[1] / params.trusses[0])


def ripeness_at(days_after_set: float, growth: GrowthParameters) -> str:
    """green, orange (breaker to light red) or red by the days since fruit set."""
    if days_after_set >= growth.red_days:
        return RIPENESS[0]
    return RIPENESS[1] if days_after_set >= growth.breaker_days else RIPENESS[2]


def grown_plant(
    kind: PlantKind = "tomato", seed: int = 0, age_days: float = 42.0, growth: GrowthParameters = GrowthParameters()
) -> Plant:
    """The plant of ``kind`` and ``seed`` ``age_days`` after its first leaf (module docstring)."""
    if age_days < 0:
        raise ValueError(f"age_days {age_days} is negative")
    params, p = KINDS[kind], growth.plastochron_days
    stem_rng = _organ_rng(seed, kind, ORGAN_STEM)
    azimuth0 = float(stem_rng.uniform(0, 2 * np.pi))
    internodes = np.array([_organ_rng(seed, kind, ORGAN_INTERNODE, k).uniform(*growth.internode)
                           for k in range(int(age_days // p) + 1)])
    node_ages = age_days - p * np.arange(len(internodes))
    soil_z = POT_HEIGHT - SOIL_BELOW_RIM
    node_z = soil_z + growth.first_node_height + np.concatenate(
        [[0.0], np.cumsum(internodes[:-1] * smoothstep(node_ages[1:] / growth.internode_days))])
    head = float(node_z[-1] + growth.head_length)
    b = PlantBuilder(stem_rng)
    points, stem_at = stem_path(stem_rng, soil_z, head)
    stem = StemStructure(points, b.polyline(points, *growth.stem_radius, ROLE_MAIN_STEM))

    leaf_az = azimuth0 + np.radians(137.5) * np.arange(len(node_z))
    for k, (z, age) in enumerate(zip(node_z, node_ages)):
        b.rng = _organ_rng(seed, kind, ORGAN_LEAF, k)
        size = growth.min_leaf_fraction + (1.0 - growth.min_leaf_fraction) * float(smoothstep(age / growth.leaf_days))
        length, leaflet = b.rng.uniform(*params.rachis_length), 0.5 * b.rng.uniform(*params.leaflet_length)
        stem.leaves.append(compound_leaf(b, stem_at(z), float(leaf_az[k]), length * size, leaflet * size))

    obstacles: dict = {"fruit": [], "stem_at": stem_at}
    fruit_info: list[Fruit] = []
    shade, calyx = [], []
    for m, leaf in enumerate(range(growth.first_truss_leaf, len(node_z), growth.leaves_per_truss)):
        b.rng = _organ_rng(seed, kind, ORGAN_TRUSS, m)
        z = 0.5 * (node_z[leaf] + node_z[leaf + 1]) if leaf + 1 < len(node_z) else node_z[leaf] + 0.5 * growth.head_length
        azimuth = leaf_az[leaf] + np.pi + b.rng.uniform(-0.6, 0.6)
        full = list(b.rng.uniform(*params.fruit_radius, size=int(b.rng.integers(*_fruit_per_truss(kind)) + 1)))
        placed = fruit_truss(b, stem_at(z), azimuth, b.rng.uniform(*params.truss_length), full, params, obstacles)
        obstacles["fruit"].extend(placed)
        pedicels = b.caps[len(b.caps) - len(placed):]
        carried = 0
        for j, ((centre, radii), pedicel) in enumerate(zip(placed, pedicels)):
            after_set = node_ages[leaf] - growth.fruit_set_days - j
            fruit_rng = _organ_rng(seed, kind, ORGAN_FRUIT, m, j)
            colour, turn = fruit_rng.uniform(0.9, 1.1, size=3), fruit_rng.uniform(0, 2 * np.pi)
            if after_set < 0 or after_set >= growth.harvest_days:
                continue  # a flower, or picked
            scale = 0.1 + 0.9 * float(smoothstep(after_set / growth.fruit_growth_days))
            now = radii * scale
            top = np.asarray(pedicel[1])
            down = (centre - top) / np.linalg.norm(centre - top)
            fruit_info.append(Fruit(tuple(map(float, top + down * now[2] * 0.85)), tuple(map(float, now)),
                                    ripeness_at(after_set, growth), m, key=f"t{m}f{j}"))
            shade.append(colour)
            calyx.append(turn)
            carried += 1
        stem.trusses.append(TrussNode(height=float(z), fruit=carried))
    plant = assemble_plant(kind, seed, b, fruit_info, stem, head, np.array(shade).reshape(-1, 3), np.array(calyx))
    plant.age_days = float(age_days)
    return plant
