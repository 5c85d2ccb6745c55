"""A procedural tomato or cherry-tomato plant as triangle meshes, written for the Cycles world alone.

Nothing here comes from ``tomato_nerf.synth``: a world that is not our own has its own plant. In metres, z up,
the pot's base at z = 0 and the stem on the z axis.

- Stem: a tube round a centreline that leans and bends smoothly (a sum of low sines), radius tapering from
  ``stem_radius`` at the soil to 55 % of it at the head (the truth's diameter: between nodes), swollen by 30 % at
  each node; a node every internode (5-9 cm, shorter at the head),
  the organs of consecutive nodes turned by the phyllotaxis angle (about 137 degrees).
- Leaf: a rachis rising from its node and arching down (a quadratic in the leaf's vertical plane), with pairs of
  ovate leaflets and a terminal one. A leaflet's outline is ``w(s) = W sin(pi s)^0.8`` along its midrib
  (``s`` in [0, 1]) with serrated teeth (``1 + tooth * |sin(teeth pi s)|`` on the margin), curled across the midrib
  (``lift = curl * x^2``) and bent down along it; leaves shorter near the head.
- Truss: a peduncle leaving the stem between nodes and hanging down; fruit along it on short pedicels, placed so
  that consecutive fruit touch. A fruit is an oblate spheroid ``(r, r, r_z)`` ribbed by
  ``1 + rib cos(lobes phi) sin(theta)^2``, a shallow stem scar at its top pole, tilted by up to 20 degrees, under
  a star of 5-6 green sepals (the calyx).
- Ripeness: each fruit's stage is a number in [0, 1] (0 green, 1 red) mapped through a continuous colour ramp
  green -> breaker -> turning -> pink -> light red -> red; lower trusses are riper.

:func:`build_plant` returns the meshes and the truth the benchmark scores against (fruit, height, leaf area,
stem and internodes).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List

import numpy as np
from jaxtyping import Float, Int

from tomato_nerf.traits.options import StructureOptions
from tomato_nerf.traits.ripeness import hue_angle, lab_of, usda_stage

REGISTERED = StructureOptions()
"""Where the stem diameter is registered and which leaves count as grown: as the traits measure them."""

PHYLLOTAXIS_DEG = 137.5
RIPENESS_RAMP = np.array([  # (ripeness, sRGB albedo) at CIELAB hue 125, 100, 84, 68, 54, 40 degrees
    [0.00, 0.381, 0.530, 0.206],  # green
    [0.20, 0.506, 0.480, 0.095],  # breakers
    [0.40, 0.573, 0.434, 0.038],  # turning
    [0.60, 0.636, 0.378, 0.050],  # pink
    [0.80, 0.683, 0.318, 0.096],  # light red
    [1.00, 0.720, 0.247, 0.156],  # red
])
"""Body colour by ripeness: a ramp through the USDA stages (lightness 52 -> 44, chroma 48 -> 62), one stage per fifth."""


@dataclass(frozen=True)
class PlantKind:
    """The kind's sizes (metres)."""

    name: str
    height: tuple  # (low, high) stem height above the soil
    fruit_radius: tuple  # (low, high) equatorial radius
    oblate: tuple  # (low, high) polar / equatorial radius
    fruit_per_truss: tuple  # (low, high), inclusive
    rib: float  # amplitude of the ribs
    trusses: tuple  # (low, high), inclusive
    leaf_length: tuple  # (low, high) of a grown leaf
    stem_radius: float


KINDS: Dict[str, PlantKind] = {
    "tomato": PlantKind("tomato", (0.55, 0.8), (0.026, 0.036), (0.78, 0.9), (3, 5), 0.035, (2, 3), (0.26, 0.38), 0.0065),
    "cherry": PlantKind("cherry", (0.6, 0.85), (0.011, 0.015), (0.92, 0.98), (7, 11), 0.01, (2, 3), (0.24, 0.34), 0.0055),
}


@dataclass
class Mesh:
    """One object of the scene: triangles, a material name, and whether it is the target (the plant in its pot)."""

    name: str
    vertices: Float[np.ndarray, "v 3"]
    faces: Int[np.ndarray, "f 3"]
    material: str
    part: str  # stem, leaf, fruit, calyx, pot, soil (scene parts: floor, pipe, ...)
    colour: tuple = (0.5, 0.5, 0.5)
    target: bool = True
    """Part of what the masks hold: the target plant with its pot and soil, as in ``tomato-nerf synth``."""

    def area(self) -> float:
        return triangle_area(self.vertices, self.faces)


def triangle_area(vertices: Float[np.ndarray, "v 3"], faces: Int[np.ndarray, "f 3"]) -> float:
    """Sum of the triangles' areas, ``|(b - a) x (c - a)| / 2`` each."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    return float(0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum())


@dataclass
class CyclesPlant:
    meshes: List[Mesh]
    truth: dict
    pot_radius: float
    pot_height: float
    leaf_meshes: List[int] = field(default_factory=list)


def _smooth_path(rng: np.random.Generator, length: float, samples: int, lean: float) -> np.ndarray:
    """A centreline from (0, 0, 0) up ``length`` along z, leaning and bending by sums of low sines."""
    t = np.linspace(0.0, 1.0, samples)
    offsets = np.zeros((samples, 2))
    for k in range(1, 4):
        amplitude = lean / k
        offsets += amplitude * np.sin(np.pi * k * t[:, None] * rng.uniform(0.6, 1.2, 2) + rng.uniform(0, 2 * np.pi, 2)) * t[:, None]
    return np.column_stack([offsets, t * length])


def tube(centre: np.ndarray, radii: np.ndarray, sides: int = 8) -> tuple:
    """A closed-side tube round a polyline (parallel-transport frames), capped at neither end."""
    tangents = np.gradient(centre, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    normal = np.cross(tangents[0], [1.0, 0.0, 0.0] if abs(tangents[0][0]) < 0.9 else [0.0, 1.0, 0.0])
    normal /= np.linalg.norm(normal)
    ring = []
    for k, tangent in enumerate(tangents):
        normal = normal - np.dot(normal, tangent) * tangent
        normal /= np.linalg.norm(normal)
        binormal = np.cross(tangent, normal)
        angles = 2 * np.pi * np.arange(sides) / sides
        ring.append(centre[k] + radii[k] * (np.cos(angles)[:, None] * normal + np.sin(angles)[:, None] * binormal))
    vertices = np.concatenate(ring)
    faces = []
    for k in range(len(centre) - 1):
        for j in range(sides):
            a, b = k * sides + j, k * sides + (j + 1) % sides
            c, d = a + sides, b + sides
            faces += [(a, b, d), (a, d, c)]
    return vertices, np.array(faces, dtype=np.int64)


def leaflet(length: float, width: float, teeth: int, tooth: float, curl: float, droop: float,
            rows: int = 10, cols: int = 6) -> tuple:
    """A leaflet in its own frame (midrib along +x from the origin, blade in x-y, +z up): a grid over
    ``s in [0, 1]`` along the midrib and ``u in [-1, 1]`` across, the margin at ``|u| = 1`` serrated."""
    s = np.linspace(0.0, 1.0, rows)
    u = np.linspace(-1.0, 1.0, 2 * cols + 1)
    ss, uu = np.meshgrid(s, u, indexing="ij")
    half = width * np.sin(np.pi * np.clip(ss, 0.0, 1.0)) ** 0.8 * (1.0 + tooth * np.abs(np.sin(teeth * np.pi * ss)))
    x = length * ss
    y = uu * half
    z = curl * (y / max(width, 1e-6)) ** 2 * width - droop * length * ss ** 2
    vertices = np.stack([x, y, z], axis=-1).reshape(-1, 3)
    n = len(u)
    faces = []
    for i in range(rows - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, i * n + j + 1, (i + 1) * n + j, (i + 1) * n + j + 1
            faces += [(a, b, d), (a, d, c)]
    return vertices, np.array(faces, dtype=np.int64)


def _frame(direction: np.ndarray) -> np.ndarray:
    """Rows: the unit direction, a horizontal side, and their up."""
    forward = direction / np.linalg.norm(direction)
    side = np.cross([0.0, 0.0, 1.0], forward)
    side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-6 else np.array([0.0, 1.0, 0.0])
    return np.stack([forward, side, np.cross(forward, side)])


def fruit_mesh(radius: float, polar: float, rib: float, lobes: int, axis: np.ndarray, centre: np.ndarray,
               rows: int = 14, cols: int = 20) -> tuple:
    """A ribbed oblate fruit with a shallow stem scar at its top pole, its polar axis along ``axis``."""
    theta = np.linspace(0.0, np.pi, rows)
    phi = np.linspace(0.0, 2 * np.pi, cols, endpoint=False)
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    scale = 1.0 + rib * np.cos(lobes * pp) * np.sin(tt) ** 2
    scar = 1.0 - 0.12 * np.exp(-(tt / 0.35) ** 2)  # the stem scar: a dimple round the top pole
    local = np.stack([radius * scale * np.sin(tt) * np.cos(pp), radius * scale * np.sin(tt) * np.sin(pp),
                      polar * scar * np.cos(tt)], axis=-1).reshape(-1, 3)
    rotation = _rotation_to(np.asarray(axis, dtype=float))
    vertices = local @ rotation.T + centre
    faces = []
    for i in range(rows - 1):
        for j in range(cols):
            a, b = i * cols + j, i * cols + (j + 1) % cols
            c, d = a + cols, b + cols
            faces += [(a, b, d), (a, d, c)]
    return vertices, np.array(faces, dtype=np.int64)


def _rotation_to(axis: np.ndarray) -> np.ndarray:
    """The rotation taking +z to the unit ``axis`` (Rodrigues)."""
    axis = axis / np.linalg.norm(axis)
    z = np.array([0.0, 0.0, 1.0])
    v, c = np.cross(z, axis), float(np.dot(z, axis))
    if np.linalg.norm(v) < 1e-9:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1.0 + c)


def calyx_mesh(top: np.ndarray, axis: np.ndarray, radius: float, sepals: int, rng: np.random.Generator) -> tuple:
    """A star of narrow triangular sepals lying on the fruit's shoulder round its top pole."""
    rotation = _rotation_to(axis)
    vertices, faces = [top], []
    for k in range(sepals):
        angle = 2 * np.pi * (k + rng.uniform(-0.15, 0.15)) / sepals
        length = radius * rng.uniform(0.55, 0.8)
        tip = np.array([length * np.cos(angle), length * np.sin(angle), -0.25 * length])
        side = np.array([-np.sin(angle), np.cos(angle), 0.0]) * 0.12 * length
        base = len(vertices)
        vertices += [top + rotation @ (0.25 * tip + side), top + rotation @ (0.25 * tip - side), top + rotation @ tip]
        faces += [(0, base, base + 2), (0, base + 2, base + 1)]
    return np.array(vertices), np.array(faces, dtype=np.int64)


def ripeness_colour(ripeness: float) -> tuple:
    """The ramp's sRGB albedo at ``ripeness`` in [0, 1]."""
    r = float(np.clip(ripeness, 0.0, 1.0))
    return tuple(float(np.interp(r, RIPENESS_RAMP[:, 0], RIPENESS_RAMP[:, k])) for k in (1, 2, 3))


def build_plant(kind: str, seed: int, offset: np.ndarray = np.zeros(3), target: bool = True) -> CyclesPlant:
    """The plant ``kind`` of ``seed`` standing in its pot at ``offset`` (module docstring)."""
    spec = KINDS[kind]
    rng = np.random.default_rng([seed, 27])
    pot_height, pot_radius = 0.17, 0.11
    height = rng.uniform(*spec.height)
    stem_line = _smooth_path(rng, height, 240, lean=0.025) + np.array([0.0, 0.0, pot_height - 0.01])
    stem_radii = spec.stem_radius * np.linspace(1.0, 0.55, len(stem_line))
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(stem_line, axis=0), axis=1))])
    # nodes: internodes shorter towards the head
    nodes, position = [], 0.12 + rng.uniform(0.0, 0.03)
    while position < arc[-1] - 0.02:
        nodes.append(position)
        position += rng.uniform(0.055, 0.09) * (1.0 - 0.35 * position / arc[-1])
    swelling = 1.0 + 0.3 * np.exp(-((arc[:, None] - np.array(nodes)[None]) / 0.006) ** 2).sum(axis=1)
    meshes: List[Mesh] = []
    v, f = tube(stem_line, stem_radii * swelling, sides=8)  # a node swells the stem by 30 % over about a centimetre
    meshes.append(Mesh("stem", v, f, "stem", "stem", (0.25, 0.42, 0.16)))
    truss_count = int(rng.integers(spec.trusses[0], spec.trusses[1] + 1))
    truss_nodes = list(range(3, 3 + 2 * truss_count, 2))[:truss_count]
    leaves, fruit, trusses = [], [], []
    azimuth = rng.uniform(0, 2 * np.pi)
    for index, along in enumerate(nodes):
        azimuth += np.radians(PHYLLOTAXIS_DEG + rng.normal(0, 8))
        at = np.array([np.interp(along, arc, stem_line[:, k]) for k in range(3)])
        youth = along / arc[-1]
        length = rng.uniform(*spec.leaf_length) * (1.0 - 0.75 * max(0.0, youth - 0.55) / 0.45)
        leaf_mesh, area = _leaf(rng, at, azimuth, length, index)
        meshes.append(leaf_mesh)
        leaves.append({"node_height": float(at[2]), "length": float(length), "one_sided_area": area})
        if index in truss_nodes:
            truss_id = len(trusses)
            ripeness = float(np.clip(1.0 - 0.45 * truss_id + rng.normal(0, 0.1), 0.0, 1.0))
            found = _truss(rng, spec, at + np.array([0, 0, 0.03]), azimuth + np.pi, truss_id, ripeness, meshes)
            fruit += found
            trusses.append({"node_height": float(at[2]), "fruit_count": len(found)})
    for mesh in meshes:
        mesh.vertices = mesh.vertices + offset
        mesh.target = target
    top = max(float(m.vertices[:, 2].max()) for m in meshes) - offset[2]
    pot_v, pot_f = _pot(pot_radius, pot_height)
    meshes.append(Mesh("pot", pot_v + offset, pot_f, "pot", "pot", (0.05, 0.05, 0.05), target=target))
    soil_v, soil_f = _disc(pot_radius * 0.93, pot_height - 0.012)
    meshes.append(Mesh("soil", soil_v + offset, soil_f, "soil", "soil", (0.16, 0.11, 0.07), target=target))
    along = [float(a) for a in nodes]
    truth = {
        "generator": "benchmarks.cycles_world", "kind": kind, "seed": seed, "units": "metres", "up": [0.0, 0.0, 1.0],
        "ground_z": 0.0, "plant_height": top,
        "plant_height_definition": "pot base (z = 0) to the highest point of the plant, along +z",
        "fruit_count": len(fruit), "truss_count": len(trusses), "fruit": fruit,
        "structure": {
            "main_stem_length": float(arc[-1]), "stem_base_z": float(stem_line[0, 2]), "head_z": float(stem_line[-1, 2]),
            "stem_diameter": _stem_diameter(stem_line, stem_radii),
            "internode_lengths": [b - a for a, b in zip(along[:-1], along[1:])],
            "leaf_count": len(leaves),
            "leaf_count_long": sum(1 for leaf in leaves if leaf["length"] >= REGISTERED.long_leaf),
            "leaf_area": float(sum(leaf["one_sided_area"] for leaf in leaves)), "leaves": leaves, "trusses": trusses,
        },
    }
    return CyclesPlant(meshes, truth, pot_radius, pot_height)


def _stem_diameter(line: np.ndarray, radii: np.ndarray) -> dict:
    """The stem's diameter between nodes ``REGISTERED.diameter_below_head`` below the head (at the base when shorter)."""
    head = float(line[-1, 2])
    at = max(float(line[0, 2]), head - REGISTERED.diameter_below_head)
    radius = float(np.interp(at, line[:, 2], radii))
    return {"height": at, "below_head": head - at, "diameter": 2 * radius}


def _leaf(rng: np.random.Generator, node: np.ndarray, azimuth: float, length: float, index: int) -> tuple:
    """A compound leaf from ``node`` towards ``azimuth``: (mesh of rachis and leaflets, one-sided blade area)."""
    out = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
    rise, fall = rng.uniform(0.5, 0.9), rng.uniform(0.9, 1.5)
    s = np.linspace(0.0, 1.0, 16)[:, None]
    rachis = node + length * (s * out * 0.9 + (rise * s - fall * s ** 2) * np.array([0.0, 0.0, 0.55]))
    parts_v, parts_f = [], []
    v, f = tube(rachis, np.full(len(rachis), 0.0018), sides=5)
    parts_v.append(v)
    parts_f.append(f)
    blade_area = 0.0
    pairs = 4 if length > 0.2 else (3 if length > 0.12 else 2)
    for k in range(pairs):
        t = 0.25 + 0.6 * k / max(pairs - 1, 1)
        base = np.array([np.interp(t, s[:, 0], rachis[:, j]) for j in range(3)])
        for sign in (-1.0, 1.0):
            direction = out * 0.55 + sign * np.array([-out[1], out[0], 0.0]) + np.array([0, 0, rng.uniform(-0.2, 0.15)])
            size = length * rng.uniform(0.26, 0.34) * (1.0 - 0.25 * k / pairs)
            v, f = leaflet(size, size * rng.uniform(0.42, 0.52), int(rng.integers(4, 7)), 0.08, rng.uniform(0.1, 0.35),
                           rng.uniform(0.05, 0.2))
            v = v @ _frame(direction) + base
            parts_v.append(v)
            parts_f.append(f)
    tip = rachis[-1]
    size = length * rng.uniform(0.33, 0.4)
    v, f = leaflet(size, size * rng.uniform(0.45, 0.55), int(rng.integers(4, 7)), 0.08, rng.uniform(0.1, 0.35), rng.uniform(0.05, 0.2))
    parts_v.append(v @ _frame(rachis[-1] - rachis[-3]) + tip)
    parts_f.append(f)
    vertices, faces, count = [], [], 0
    for k, (v, f) in enumerate(zip(parts_v, parts_f)):
        vertices.append(v)
        faces.append(f + count)
        if k > 0:
            blade_area += triangle_area(v, f)
        count += len(v)
    mesh = Mesh(f"leaf_{index:02d}", np.concatenate(vertices), np.concatenate(faces), "leaf", "leaf", (0.2, 0.4, 0.12))
    return mesh, blade_area


def _truss(rng, spec: PlantKind, start: np.ndarray, azimuth: float, truss_id: int, ripeness: float,
           meshes: List[Mesh]) -> list:
    """A hanging peduncle with touching fruit on pedicels; returns the fruit truth records."""
    count = int(rng.integers(spec.fruit_per_truss[0], spec.fruit_per_truss[1] + 1))
    out = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
    side = np.array([-out[1], out[0], 0.0])
    radii = rng.uniform(*spec.fruit_radius, count)
    records = []
    hang = out * 0.8 + np.array([0.0, 0.0, -0.6])
    hang /= np.linalg.norm(hang)
    peduncle = [start, start + out * 0.04 + np.array([0.0, 0.0, -0.01])]
    centre = peduncle[-1] + np.array([0.0, 0.0, -0.02 - radii[0]])
    for k in range(count):
        if k:  # the next fruit touches the last: centres r_k + r_(k-1) apart, zig-zagging either side of the axis
            step = hang + side * (0.9 if k % 2 else -0.9)
            centre = centre + (radii[k] + radii[k - 1]) * 0.99 * step / np.linalg.norm(step)
        polar = radii[k] * rng.uniform(*spec.oblate)
        tilt = np.radians(rng.uniform(0, 20))
        turn = rng.uniform(0, 2 * np.pi)
        axis = np.array([np.sin(tilt) * np.cos(turn), np.sin(tilt) * np.sin(turn), np.cos(tilt)])
        lobes = int(rng.integers(5, 8))
        v, f = fruit_mesh(radii[k], polar, spec.rib, lobes, axis, centre)
        own = float(np.clip(ripeness + rng.normal(0, 0.06) - 0.04 * k, 0.0, 1.0))
        colour = ripeness_colour(own)
        meshes.append(Mesh(f"fruit_t{truss_id}_{k}", v, f, "fruit", "fruit", colour))
        top = centre + axis * polar * 0.88
        v, f = calyx_mesh(top, axis, radii[k], int(rng.integers(5, 7)), rng)
        meshes.append(Mesh(f"calyx_t{truss_id}_{k}", v, f, "calyx", "calyx", (0.22, 0.4, 0.12)))
        if k:
            peduncle.append(peduncle[-1] + (radii[k] + radii[k - 1]) * 0.99 * hang)
        pv, pf = tube(np.stack([peduncle[-1], top]), np.full(2, 0.0012), sides=4)
        meshes.append(Mesh(f"pedicel_t{truss_id}_{k}", pv, pf, "stem", "stem", (0.25, 0.42, 0.16)))
        hue = float(hue_angle(lab_of(np.array([colour])))[0])
        records.append({
            "id": len(records), "truss": truss_id, "centre": centre.tolist(), "radii": [radii[k], radii[k], polar],
            "axis": axis.tolist(), "equatorial_diameter": 2 * radii[k], "polar_diameter": 2 * polar,
            "volume": 4.0 / 3.0 * np.pi * radii[k] ** 2 * polar, "ribs": lobes, "ripeness": own,
            "colour_rgb": list(colour), "hue_deg": hue, "usda_stage": usda_stage(hue),
        })
    line = np.array(peduncle)
    if len(line) >= 2:
        v, f = tube(line, np.full(len(line), 0.0022), sides=5)
        meshes.append(Mesh(f"peduncle_t{truss_id}", v, f, "stem", "stem", (0.25, 0.42, 0.16)))
    return records


def _pot(radius: float, height: float, sides: int = 32) -> tuple:
    """A slightly tapered open pot (side wall and a rim), base at z = 0."""
    angles = 2 * np.pi * np.arange(sides) / sides
    bottom = np.column_stack([0.8 * radius * np.cos(angles), 0.8 * radius * np.sin(angles), np.zeros(sides)])
    top = np.column_stack([radius * np.cos(angles), radius * np.sin(angles), np.full(sides, height)])
    vertices = np.concatenate([bottom, top])
    faces = []
    for j in range(sides):
        a, b = j, (j + 1) % sides
        faces += [(a, b, b + sides), (a, b + sides, a + sides)]
    return vertices, np.array(faces, dtype=np.int64)


def _disc(radius: float, z: float, sides: int = 32) -> tuple:
    angles = 2 * np.pi * np.arange(sides) / sides
    vertices = np.vstack([[0.0, 0.0, z], np.column_stack([radius * np.cos(angles), radius * np.sin(angles), np.full(sides, z)])])
    faces = [(0, 1 + j, 1 + (j + 1) % sides) for j in range(sides)]
    return vertices, np.array(faces, dtype=np.int64)


def surface_points(meshes: List[Mesh], count: int, seed: int) -> tuple:
    """(points, part names) sampled uniformly by area on the target's meshes (the plant, its pot and soil)."""
    rng = np.random.default_rng(seed)
    tris, parts = [], []
    for mesh in meshes:
        if not mesh.target:
            continue
        tri = mesh.vertices[mesh.faces]
        tris.append(tri)
        parts += [mesh.part] * len(tri)
    tri = np.concatenate(tris)
    areas = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    pick = rng.choice(len(tri), size=count, p=areas / areas.sum())
    a, b = rng.random((2, count))
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    t = tri[pick]
    points = t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])
    return points, np.array(parts)[pick]
