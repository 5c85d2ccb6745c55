"""A procedural tomato plant in a pot, built from analytic primitives (metres, z up, pot base at z = 0).

Structure, loosely after tomato morphology: a gently curving main stem rising from the soil; compound leaves
at nodes in a 137.5 degree spiral, each a drooping rachis carrying opposite leaflet pairs, small
intercalary leaflets and a terminal leaflet; fruit trusses between the leaves, each a peduncle arcing
down with fruit hanging on pedicels, ripest (red) on the lowest truss, greener higher up. Everything
follows from ``numpy.random.default_rng(seed)`` and the kind's parameters.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Literal, Optional

import numpy as np

from tomato_nerf.synth.primitives import Capsules, Ellipsoids
from tomato_nerf.synth.sheets import Discs, Frustums, Leaflets
from tomato_nerf.synth.structure import LeafNode, StemStructure, TrussNode

PlantKind = Literal["tomato", "cherry"]

# Part labels (also written per point in gt_points.ply).
PART_STEM, PART_LEAF, PART_FRUIT, PART_POT, PART_SOIL = 1, 2, 3, 4, 5
PART_NAMES = {PART_STEM: "stem", PART_LEAF: "leaf", PART_FRUIT: "fruit", PART_POT: "pot", PART_SOIL: "soil"}

# Capsule roles (they share the stem texture with small colour changes).
ROLE_MAIN_STEM, ROLE_LEAF_STALK, ROLE_TRUSS = 0, 1, 2

RIPENESS = ("red", "orange", "green")


@dataclass(frozen=True)
class KindParameters:
    """Size ranges of one plant kind (metres)."""

    fruit_radius: tuple[float, float]
    fruit_aspect: float  # polar / equatorial radius (tomatoes are oblate)
    fruit_count: tuple[int, int]
    trusses: tuple[int, int]
    truss_length: tuple[float, float]
    pedicel: float
    stem_top: tuple[float, float]
    leaves: tuple[int, int]
    rachis_length: tuple[float, float]
    leaflet_length: tuple[float, float]


KINDS: dict[str, KindParameters] = {
    "tomato": KindParameters(
        fruit_radius=(0.030, 0.040),
        fruit_aspect=0.85,
        fruit_count=(6, 10),
        trusses=(2, 3),
        truss_length=(0.17, 0.22),
        pedicel=0.018,
        stem_top=(0.72, 0.88),
        leaves=(10, 12),
        rachis_length=(0.24, 0.34),
        leaflet_length=(0.08, 0.11),
    ),
    "cherry": KindParameters(
        fruit_radius=(0.010, 0.015),
        fruit_aspect=0.95,
        fruit_count=(30, 60),
        trusses=(4, 5),
        truss_length=(0.20, 0.28),
        pedicel=0.012,
        stem_top=(0.70, 0.90),
        leaves=(11, 13),
        rachis_length=(0.20, 0.30),
        leaflet_length=(0.06, 0.085),
    ),
}

POT_HEIGHT, POT_R_BOTTOM, POT_R_TOP, SOIL_BELOW_RIM = 0.17, 0.08, 0.105, 0.02


@dataclass
class Fruit:
    center: tuple[float, float, float]
    radii: tuple[float, float, float]
    ripeness: str
    truss: int
    key: str = ""
    """The same fruit's name at every age of a plant that grows (:mod:`tomato_nerf.synth.growth`: truss t, fruit f
    of it: ``"t<t>f<f>"``); empty otherwise."""


@dataclass
class Plant:
    """The scene's surfaces, grouped by primitive type, with per-primitive appearance attributes."""

    kind: str
    seed: int
    fruit: Ellipsoids
    stalks: Capsules
    leaflets: Leaflets
    pot: Frustums
    soil: Discs
    fruit_info: list[Fruit]
    attrs: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    stem_top: float = 0.0
    stem: Optional[StemStructure] = None
    """The main stem, its leaves and trusses (the structure traits' truth)."""
    age_days: Optional[float] = None
    """Days since its first leaf, for a plant that grows (:func:`tomato_nerf.synth.growth.grown_plant`)."""

    def groups(self) -> dict[str, object]:
        return {"fruit": self.fruit, "stalks": self.stalks, "leaflets": self.leaflets, "pot": self.pot, "soil": self.soil}

    def part_of(self, group: str) -> np.ndarray:
        """Part label of every primitive of ``group``."""
        return self.attrs[group]["part"]

    def aabb(self, include_pot: bool = True) -> tuple[np.ndarray, np.ndarray]:
        lows, highs = [], []
        for name, g in self.groups().items():
            if not include_pot and name in ("pot", "soil"):
                continue
            for i in range(g.n):
                lo, hi = g.aabb(i)
                lows.append(lo)
                highs.append(hi)
        return np.min(lows, axis=0), np.max(highs, axis=0)

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        lo, hi = self.aabb()
        center = 0.5 * (lo + hi)
        radius = 0.0
        for g in self.groups().values():
            c, r = g.bounding_spheres()
            if len(r):
                radius = max(radius, float(np.max(np.linalg.norm(c - center, axis=1) + r)))
        return center, radius


class PlantBuilder:
    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.caps: list[tuple[np.ndarray, np.ndarray, float, int]] = []
        self.leaflets: list[dict] = []

    def polyline(self, points: np.ndarray, r0: float, r1: float, role: int) -> np.ndarray:
        """Capsules along ``points``, radii from r0 to r1; returns the segments' radii."""
        radii = np.linspace(r0, r1, len(points) - 1)
        for p, q, r in zip(points[:-1], points[1:], radii):
            self.caps.append((p, q, float(r), role))
        return radii

    def leaflet(self, base: np.ndarray, axis_u: np.ndarray, normal_hint: np.ndarray, half_length: float) -> None:
        rng = self.rng
        axis_u = axis_u / np.linalg.norm(axis_u)
        axis_v = np.cross(normal_hint, axis_u)
        axis_v /= np.linalg.norm(axis_v)
        center = base + axis_u * (half_length + 0.004)
        self.caps.append((base, base + axis_u * 0.006, 0.0012, ROLE_LEAF_STALK))  # petiolule
        self.leaflets.append(
            dict(
                center=center,
                u=axis_u,
                v=axis_v,
                a=half_length,
                b=half_length * rng.uniform(0.55, 0.7),
                taper=rng.uniform(0.1, 0.3),
                teeth=float(rng.integers(5, 9)),
                depth=rng.uniform(0.04, 0.1),
                tint=rng.uniform(0.85, 1.15, size=3) * np.array([1.0, rng.uniform(0.92, 1.08), 1.0]),
            )
        )


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def stem_path(rng: np.random.Generator, z0: float, z1: float) -> tuple[np.ndarray, Callable[[np.ndarray], np.ndarray]]:
    """Stem centreline as a function of height: two random sine bends of ~1.5 cm in x and y."""
    amp = rng.uniform(0.006, 0.016, size=(2, 2))
    wavelength = rng.uniform(0.35, 0.8, size=(2, 2))
    phase = rng.uniform(0, 2 * np.pi, size=(2, 2))

    def at(z: np.ndarray) -> np.ndarray:
        z = np.asarray(z, dtype=float)
        h = z - z0
        xy = [sum(amp[a, k] * (np.sin(2 * np.pi * h / wavelength[a, k] + phase[a, k]) - np.sin(phase[a, k])) for k in range(2)) for a in range(2)]
        return np.stack([xy[0], xy[1], z], axis=-1)

    zs = np.linspace(z0, z1, max(int((z1 - z0) / 0.04), 4) + 1)
    return at(zs), at


def compound_leaf(b: PlantBuilder, node: np.ndarray, azimuth: float, length: float, leaflet_half: float) -> LeafNode:
    """Compound leaf: rachis rising at 35-60 degrees then drooping; 4 leaflet pairs, 3 small pairs, 1 terminal.
    Its length: the rachis (the rendered polyline) plus the terminal leaflet's petiolule gap and blade."""
    rng = b.rng
    h = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
    side = np.array([-h[1], h[0], 0.0])
    rise = np.tan(np.radians(rng.uniform(35, 60)))
    droop = rng.uniform(0.7, 1.3) * rise
    curl = rng.uniform(-0.12, 0.12)

    def rachis(s):
        s = np.asarray(s, dtype=float)[..., None]
        return node + length * (h * s + side * curl * s**2 + np.array([0, 0, 1.0]) * (rise * s - droop * s**2) * 0.6)

    s = np.linspace(0.0, 1.0, 6)
    b.polyline(rachis(s), 0.0026, 0.0013, ROLE_LEAF_STALK)
    first = len(b.leaflets)

    def tangent(s):
        return _unit(rachis(s + 1e-3) - rachis(s - 1e-3))

    pairs = [(0.25, 0.65), (0.45, 0.85), (0.65, 1.0), (0.85, 0.9), (0.35, 0.3), (0.55, 0.35), (0.75, 0.3)]
    for s_k, size in pairs:
        p, t = rachis(s_k), tangent(s_k)
        lateral = _unit(np.cross(np.array([0, 0, 1.0]), t))
        for sign in (-1.0, 1.0):
            angle = np.radians(rng.uniform(50, 75))
            axis = np.cos(angle) * t + np.sin(angle) * sign * lateral
            axis[2] -= np.tan(np.radians(rng.uniform(5, 30)))  # leaflets droop from the rachis
            hint = _unit(np.array([0, 0, 1.0]) + rng.normal(scale=0.3, size=3))
            b.leaflet(p, axis, hint, leaflet_half * size * rng.uniform(0.9, 1.1))
    p_end, t_end = rachis(1.0), tangent(0.999)
    axis = t_end + rng.normal(scale=0.15, size=3)
    axis[2] -= 0.3
    b.leaflet(p_end, axis, _unit(np.array([0, 0, 1.0]) + rng.normal(scale=0.3, size=3)), leaflet_half * 1.05)
    rachis_length = float(np.linalg.norm(np.diff(rachis(s), axis=0), axis=1).sum())
    terminal = b.leaflets[-1]
    return LeafNode(height=float(node[2]), length=rachis_length + 0.004 + 2.0 * terminal["a"], leaflets=(first, len(b.leaflets)))


def fruit_truss(
    b: PlantBuilder,
    node: np.ndarray,
    azimuth: float,
    length: float,
    radii: list[float],
    params: KindParameters,
    obstacles: dict,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Peduncle arcing out and down; fruit hang on pedicels alternating left and right. Returns placed fruit."""
    rng = b.rng
    h = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
    side = np.array([-h[1], h[0], 0.0])
    zig = rng.uniform(0.03, 0.08)

    def backbone(s):
        s = np.asarray(s, dtype=float)[..., None]
        return node + length * (0.75 * h * s + side * zig * np.sin(3 * np.pi * s) + np.array([0, 0, 1.0]) * (0.3 * s - 0.7 * s**2))

    b.polyline(backbone(np.linspace(0, 1, 9)), 0.0024, 0.0016, ROLE_TRUSS)
    placed = []
    m = len(radii)
    along = np.linspace(0.3, 1.0, m) if m > 1 else np.array([0.65])
    for j, (s_j, r) in enumerate(zip(along, radii)):
        attach = backbone(s_j)
        rz = r * params.fruit_aspect
        for attempt in range(10):
            sign = (-1.0) ** (j + attempt)
            lateral = sign * side * (r + 0.004) * rng.uniform(0.6, 1.3) + h * rng.uniform(-0.5, 0.8) * r
            center = attach + lateral + np.array([0, 0, -(params.pedicel + rz)]) * rng.uniform(0.8, 1.3)
            if _fits(center, r, rz, placed, obstacles):
                break
        else:
            continue
        top = center + _unit(attach - center) * rz * 0.85
        b.caps.append((attach, top, 0.0013 if r < 0.02 else 0.0018, ROLE_TRUSS))
        placed.append((center, np.array([r, r, rz])))
    return placed


def _fits(center, r, rz, placed, obstacles) -> bool:
    """No overlap with placed fruit (2 mm gap), the stem, the pot, or the ground."""
    for c, radii in placed + obstacles["fruit"]:
        if np.linalg.norm(center - c) < r + radii[0] + 0.002:
            return False
    stem_xy = obstacles["stem_at"](center[2])[:2]
    if np.linalg.norm(center[:2] - stem_xy) < r + 0.012:
        return False
    if center[2] - rz < POT_HEIGHT + 0.01 and np.linalg.norm(center[:2]) < POT_R_TOP + r + 0.01:
        return False
    return center[2] - rz > 0.02


SEEDLING_STEM = 0.3
"""Stems shorter than this (m above the soil) make a seedling: leaves only, no trusses."""


def build_plant(kind: PlantKind = "tomato", seed: int = 0, stem_top: Optional[float] = None) -> Plant:
    """Generate the plant for ``kind`` and ``seed`` (same inputs, same plant).

    ``stem_top`` (m above the floor; None = the kind's range): a seedling or a tall plant. With s = stem length /
    the kind's mean stem length, the leaf and truss counts scale with s and the leaves with min(1, sqrt(s)); the
    first node stands a fifth of the stem above the soil.
    """
    params = KINDS[kind]
    rng = np.random.default_rng([seed, list(KINDS).index(kind)])
    b = PlantBuilder(rng)
    soil_z = POT_HEIGHT - SOIL_BELOW_RIM
    top = rng.uniform(*params.stem_top) if stem_top is None else float(stem_top)
    stretch = 1.0 if stem_top is None else (top - soil_z) / (float(np.mean(params.stem_top)) - soil_z)
    if top - soil_z < 0.08:
        raise ValueError(f"stem_top {top:.2f} m leaves less than 8 cm of stem above the soil at {soil_z:.2f} m")
    stem_points, stem_at = stem_path(rng, soil_z, top)
    stem = StemStructure(stem_points, b.polyline(stem_points, 0.0075 * min(1.0, np.sqrt(stretch)), 0.0035, ROLE_MAIN_STEM))

    n_leaves = max(3, int(round(rng.integers(params.leaves[0], params.leaves[1] + 1) * stretch)))
    leaf_size = min(1.0, float(np.sqrt(stretch)))
    first_node = soil_z + 0.2 * (top - soil_z) if stem_top is not None else 0.28
    node_z = np.linspace(first_node, top - 0.05 * leaf_size, n_leaves) + rng.uniform(-0.012, 0.012, size=n_leaves) * leaf_size
    azimuth0 = rng.uniform(0, 2 * np.pi)
    leaf_az = azimuth0 + np.radians(137.5) * np.arange(n_leaves)
    for k, (z, az) in enumerate(zip(node_z, leaf_az)):
        rel = k / max(n_leaves - 1, 1)
        length = rng.uniform(*params.rachis_length) * (1.0 - 0.4 * rel) * leaf_size
        leaflet_half = 0.5 * rng.uniform(*params.leaflet_length) * (1.0 - 0.3 * rel) * leaf_size
        stem.leaves.append(compound_leaf(b, stem_at(z), az, length, leaflet_half))

    # Trusses sit between leaves, on the far side of the leaf below them; lowest first.
    n_trusses = int(rng.integers(params.trusses[0], params.trusses[1] + 1))
    target = int(rng.integers(params.fruit_count[0], params.fruit_count[1] + 1))
    if stem_top is not None:
        n_trusses = 0 if top - soil_z < SEEDLING_STEM else max(1, int(round(n_trusses * stretch)))
        target = max(n_trusses, int(round(target * stretch)))
    slots = np.linspace(1, n_leaves - 2, n_trusses).round().astype(int)
    per_truss = np.full(n_trusses, target // max(n_trusses, 1))
    per_truss[: target % max(n_trusses, 1)] += 1
    obstacles = {"fruit": [], "stem_at": stem_at}
    fruit_info: list[Fruit] = []
    for t, (slot, count) in enumerate(zip(slots, per_truss)):
        z = 0.5 * (node_z[slot] + node_z[slot + 1]) if slot + 1 < n_leaves else node_z[slot] + 0.03
        az = leaf_az[slot] + np.pi + rng.uniform(-0.6, 0.6)
        radii = list(rng.uniform(*params.fruit_radius, size=count))
        placed = fruit_truss(b, stem_at(z), az, rng.uniform(*params.truss_length), radii, params, obstacles)
        stem.trusses.append(TrussNode(height=float(z), fruit=len(placed)))
        obstacles["fruit"].extend(placed)
        rank = t / max(n_trusses - 1, 1)  # 0 = lowest truss (ripest)
        p_red = 0.8 - 0.65 * rank
        p_orange = 0.15 + 0.2 * (1 - abs(2 * rank - 1))
        for c, r in placed:
            u = rng.uniform()
            ripeness = "red" if u < p_red else ("orange" if u < p_red + p_orange else "green")
            fruit_info.append(Fruit(tuple(map(float, c)), tuple(map(float, r)), ripeness, t))
    if len(fruit_info) >= 3:  # always show all three ripeness stages
        fruit_info[0].ripeness = "red"
        fruit_info[-1].ripeness = "green"
        if not any(f.ripeness == "orange" for f in fruit_info):
            fruit_info[len(fruit_info) // 2].ripeness = "orange"

    n_fruit = len(fruit_info)
    shade = rng.uniform(0.9, 1.1, size=(n_fruit, 3))
    calyx_turn = rng.uniform(0, 2 * np.pi, size=n_fruit)
    return assemble_plant(kind, seed, b, fruit_info, stem, float(top), shade, calyx_turn)


def assemble_plant(
    kind: str, seed: int, b: PlantBuilder, fruit_info: list[Fruit], stem: StemStructure, top: float,
    shade: np.ndarray, calyx_turn: np.ndarray,
) -> Plant:
    """The :class:`Plant` of what ``b`` built, with ``fruit_info`` (one per fruit) and the fruit's colour ``shade``
    (n, 3) and calyx turn (n,)."""
    caps = b.caps
    stalks = Capsules(
        a=np.array([c[0] for c in caps]), b=np.array([c[1] for c in caps]), r=np.array([c[2] for c in caps])
    )
    lf = b.leaflets
    leaflets = Leaflets(
        centers=np.array([d["center"] for d in lf]),
        axis_u=np.array([d["u"] for d in lf]),
        axis_v=np.array([d["v"] for d in lf]),
        half_length=np.array([d["a"] for d in lf]),
        half_width=np.array([d["b"] for d in lf]),
        taper=np.array([d["taper"] for d in lf]),
        teeth=np.array([d["teeth"] for d in lf]),
        tooth_depth=np.array([d["depth"] for d in lf]),
    )
    fruit = Ellipsoids(centers=np.array([f.center for f in fruit_info]).reshape(-1, 3),
                       radii=np.array([f.radii for f in fruit_info]).reshape(-1, 3))
    pot = Frustums(
        base_z=np.array([0.0]), height=np.array([POT_HEIGHT]), r_bottom=np.array([POT_R_BOTTOM]), r_top=np.array([POT_R_TOP])
    )
    soil_z = POT_HEIGHT - SOIL_BELOW_RIM
    soil = Discs(centers=np.array([[0.0, 0.0, soil_z]]), radius=np.array([pot.radius_at(0, soil_z)]))
    attrs = {
        "fruit": {
            "part": np.full(fruit.n, PART_FRUIT),
            "ripeness": np.array([RIPENESS.index(f.ripeness) for f in fruit_info], dtype=int),
            "shade": shade,
            "calyx_turn": calyx_turn,
        },
        "stalks": {"part": np.full(stalks.n, PART_STEM), "role": np.array([c[3] for c in caps])},
        "leaflets": {"part": np.full(leaflets.n, PART_LEAF), "tint": np.array([d["tint"] for d in lf])},
        "pot": {"part": np.array([PART_POT])},
        "soil": {"part": np.array([PART_SOIL])},
    }
    return Plant(kind=kind, seed=seed, fruit=fruit, stalks=stalks, leaflets=leaflets, pot=pot, soil=soil,
                 fruit_info=fruit_info, attrs=attrs, stem_top=float(top), stem=stem)
