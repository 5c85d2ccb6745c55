"""A near background with parallax (``--background near``): a floor, walls and neighbouring plants.

Everything here is geometry at 1-4 m, ray-cast like the plant, so a background point moves between views
as a near point does (unlike the direction-only greenhouse of ``Materials.background``):

- the floor is the plane ``z = 0`` the pot stands on, concrete with a non-repeating solid-noise texture
  (three scales of :class:`WaveNoise`, grit, stains) and soft contact shadows under the pots;
- four walls of an axis-aligned room, ``wall_height`` tall; a ray that leaves over their top sees the
  glazed roof of the direction-only environment (far enough to be at infinity);
- neighbouring plants of the same kind and other seeds in two rows parallel to the x axis, 1.5-3 m from
  the target, placed outside the camera orbit so no camera stands inside one; the row at ``+y`` has a
  plant straight behind the target for the cameras near ``-y``.

``texture="regular"`` (``--background-texture regular``) builds what makes structure-from-motion fail
in a greenhouse instead: everything repeats at a fixed period.

- the floor is identical square tiles ``TILE`` (0.3 m) wide with grout lines, the same pattern in every
  tile (a noise evaluated in tile-local coordinates ``(x mod TILE, y mod TILE)``);
- the walls are identical glass panes ``PANE`` (0.6 m) wide above a kick wall, aluminium glazing bars,
  steel posts every ``POST`` (1.8 m) and two heating pipes, all periodic along the wall and the same on
  every wall;
- the neighbours are exact copies of the target (same kind, seed and orientation) on a square grid of
  pitch ``spacing`` (a whole number of tiles) with the target in the middle: eight plants, so that from
  every camera one of them stands straight behind the target or within 22.5 deg of it.

Masks, depth and the true surface stay the target's: the renderer marks a pixel as the plant only when
the target is the nearest hit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from jaxtyping import Float

from tomato_nerf.synth.noise import WaveNoise, smoothstep
from tomato_nerf.synth.plant import Plant, build_plant

BACKGROUNDS = ("infinity", "near")
TEXTURES = ("random", "regular")
HIT_NONE, HIT_FLOOR, HIT_WALL = 0, 1, 2
TILE = 0.3  # m, floor tile pitch (regular texture)
GROUT = 0.012  # m, grout line width
PANE = 0.6  # m, glass pane width along the wall (2 tiles)
POST = 1.8  # m, steel post pitch (3 panes)
KICK_WALL = 0.8  # m, height of the low wall under the glass


@dataclass
class Neighbour:
    plant: Plant
    seed: int
    offset: np.ndarray  # where its pot base stands (z = 0)


@dataclass
class Surroundings:
    """Room (``half_x``, ``half_y`` about the target's pot, ``wall_height``) and the neighbour plants."""

    half_x: float
    half_y: float
    wall_height: float
    neighbours: list[Neighbour] = field(default_factory=list)
    seed: int = 0
    texture: str = "random"  # 'random': solid noise; 'regular': periodic tiles, panes, posts (see module doc)

    def __post_init__(self):
        rng = np.random.default_rng([self.seed, 13])
        self.concrete = WaveNoise(rng, 0.6, octaves=3, waves_per_octave=10)
        self.stain = WaveNoise(rng, 0.25, octaves=2, waves_per_octave=10)
        self.grit = WaveNoise(rng, 18.0, octaves=4, waves_per_octave=10)
        self.sheet = WaveNoise(rng, 1.5, octaves=3, waves_per_octave=8)
        if self.texture == "regular":  # own stream: the random texture's noises stay as they were
            tile_rng = np.random.default_rng([self.seed, 14])
            self.tile_pattern = WaveNoise(tile_rng, 1.0 / TILE, octaves=3, waves_per_octave=8, dim=2)
            self.pane_pattern = WaveNoise(tile_rng, 1.0 / PANE, octaves=2, waves_per_octave=8, dim=2)

    def describe(self) -> dict:
        """What ``scene.json`` records about the surroundings."""
        out = {
            "floor_z": 0.0,
            "walls": {"x": [-self.half_x, self.half_x], "y": [-self.half_y, self.half_y], "height": self.wall_height},
            "neighbours": [{"seed": n.seed, "position": n.offset.tolist()} for n in self.neighbours],
            "texture": self.texture,
        }
        if self.texture == "regular":
            out["periods_m"] = {"floor_tile": TILE, "grout": GROUT, "glass_pane": PANE, "post": POST, "kick_wall_height": KICK_WALL}
        return out

    def intersect(self, origins: Float[np.ndarray, "n 3"], directions: Float[np.ndarray, "n 3"]) -> tuple[np.ndarray, np.ndarray]:
        """Ray parameter and kind (floor / wall / none) of the first hit with the floor or the walls.

        Cameras are inside the room: the walls are its exit, ``t = min_axis (+-half - o) / d``; a wall hit
        above ``wall_height`` is no hit (the ray leaves through the roof).
        """
        o = np.broadcast_to(origins, directions.shape)
        d = directions
        with np.errstate(divide="ignore", invalid="ignore"):
            t_floor = np.where(d[:, 2] < 0, -o[:, 2] / d[:, 2], np.inf)
            tx = np.where(d[:, 0] != 0, (np.sign(d[:, 0]) * self.half_x - o[:, 0]) / d[:, 0], np.inf)
            ty = np.where(d[:, 1] != 0, (np.sign(d[:, 1]) * self.half_y - o[:, 1]) / d[:, 1], np.inf)
        t_wall = np.minimum(tx, ty)
        z_wall = o[:, 2] + t_wall * d[:, 2]
        t_wall = np.where(z_wall <= self.wall_height, t_wall, np.inf)
        t = np.minimum(t_floor, t_wall)
        kind = np.where(np.isinf(t), HIT_NONE, np.where(t_floor <= t_wall, HIT_FLOOR, HIT_WALL))
        return t, kind

    def albedo(self, points: Float[np.ndarray, "n 3"], kind: np.ndarray) -> Float[np.ndarray, "n 3"]:
        """sRGB albedo of floor and wall points (solid textures: the same from every view)."""
        if self.texture == "regular":
            return self._regular_albedo(np.asarray(points, dtype=np.float32), kind)
        p = np.asarray(points, dtype=np.float32)
        out = np.zeros((len(p), 3), dtype=np.float32)
        floor = kind == HIT_FLOOR
        if floor.any():
            q = p[floor]
            c = np.array([0.50, 0.47, 0.42], dtype=np.float32)
            c = c * (1.0 + 0.12 * self.concrete(q) + 0.10 * self.grit(q))[:, None]
            dark = 0.35 * smoothstep(0.8, 1.5, self.stain(q))  # damp patches
            c = c * (1.0 - dark)[:, None] + np.array([0.22, 0.20, 0.17], dtype=np.float32) * dark[:, None]
            light = 0.5 * smoothstep(1.6, 2.1, self.grit(q * 0.7))  # pale chips
            c = c * (1.0 - light)[:, None] + np.array([0.82, 0.80, 0.74], dtype=np.float32) * light[:, None]
            occlusion = np.ones(len(q), dtype=np.float32)
            for centre in [np.zeros(3)] + [n.offset for n in self.neighbours]:  # soft shadow around each pot
                r = np.hypot(q[:, 0] - centre[0], q[:, 1] - centre[1])
                occlusion *= 1.0 - 0.55 * smoothstep(0.30, 0.09, r)
            out[floor] = c * occlusion[:, None]
        wall = kind == HIT_WALL
        if wall.any():
            q = p[wall]
            along = np.where(np.abs(np.abs(q[:, 0]) - self.half_x) < 1e-3, q[:, 1], q[:, 0])
            c = np.array([0.78, 0.80, 0.76], dtype=np.float32) * (1.0 + 0.06 * self.sheet(q) + 0.04 * self.grit(q))[:, None]
            ribs = 0.5 + 0.5 * np.cos(2 * np.pi * (along / 0.17 + 0.3 * self.sheet(q * 0.5)))  # corrugated sheet
            c *= (0.9 + 0.1 * ribs)[:, None]
            post = np.abs(np.mod(along / 1.9 + 0.23, 1.0) - 0.5) > 0.47  # steel posts every 1.9 m
            c = np.where(post[:, None], np.array([0.40, 0.42, 0.44], dtype=np.float32), c)
            z = q[:, 2]
            for height in (0.35, 0.55):  # heating pipes: bright tops, dark undersides
                w = np.clip(1.0 - np.abs(z - height) / 0.03, 0.0, 1.0)
                pipe = np.array([0.55, 0.56, 0.58], dtype=np.float32) * (0.6 + 0.4 * np.clip((z - height) / 0.03 + 0.5, 0, 1))[:, None]
                c = np.where((w > 0)[:, None], pipe, c)
            c = np.where((z < 0.12)[:, None], c * np.float32(0.55), c)  # dirty skirting
            out[wall] = c
        return out.clip(0.0, 1.0)

    def _pot_occlusion(self, q: np.ndarray) -> np.ndarray:
        """Soft contact shadow around every pot: ``prod_k (1 - 0.55 smoothstep(0.30, 0.09, r_k))``."""
        occlusion = np.ones(len(q), dtype=np.float32)
        for centre in [np.zeros(3)] + [n.offset for n in self.neighbours]:
            r = np.hypot(q[:, 0] - centre[0], q[:, 1] - centre[1])
            occlusion *= 1.0 - 0.55 * smoothstep(0.30, 0.09, r)
        return occlusion

    def _along_wall(self, q: np.ndarray) -> np.ndarray:
        """Coordinate along the wall a point lies on: y on the walls at x = +-half_x, else x."""
        return np.where(np.abs(np.abs(q[:, 0]) - self.half_x) < 1e-3, q[:, 1], q[:, 0])

    def _regular_albedo(self, p: np.ndarray, kind: np.ndarray) -> np.ndarray:
        """Periodic floor and walls: every tile and every pane has the same pattern.

        Floor: tile-local ``(u, v) = (x, y) mod TILE``; grout where ``min(u, TILE - u)`` or
        ``min(v, TILE - v) < GROUT / 2``; inside, ``c (1 + 0.10 n(u, v))`` with one 2-D noise ``n``
        (``tile_pattern``) shared by all tiles. Walls: ``a`` along the wall, ``z`` up, pane-local
        ``a mod PANE``: kick wall below ``KICK_WALL`` (concrete blocks of one pane, the same mottling each),
        glass above (a vertical reflection gradient that repeats per pane), glazing bars at pane edges and
        every PANE in height, posts every POST, pipes at 0.35 / 0.55 m.
        """
        out = np.zeros((len(p), 3), dtype=np.float32)
        floor = kind == HIT_FLOOR
        if floor.any():
            q = p[floor]
            local = np.mod(q[:, :2] + 0.5 * TILE, TILE)  # the target's pot stands in the middle of a tile
            c = np.array([0.62, 0.56, 0.48], dtype=np.float32) * (1.0 + 0.10 * self.tile_pattern(local))[:, None]
            edge = np.minimum(local, TILE - local).min(axis=1)
            grout = smoothstep(0.5 * GROUT + 0.002, 0.5 * GROUT, edge)  # anti-aliased line
            c = c * (1.0 - grout)[:, None] + np.array([0.30, 0.29, 0.27], dtype=np.float32) * grout[:, None]
            out[floor] = c * self._pot_occlusion(q)[:, None]
        wall = kind == HIT_WALL
        if wall.any():
            q = p[wall]
            along, z = self._along_wall(q), q[:, 2]
            a = np.mod(along + 0.5 * PANE, PANE)  # pane-local, 0..PANE
            local = np.stack([a, np.mod(z, PANE)], axis=1)
            kick = np.array([0.66, 0.64, 0.60], dtype=np.float32) * (1.0 + 0.08 * self.pane_pattern(local))[:, None]
            seam = smoothstep(0.012, 0.006, np.minimum(a, PANE - a))
            kick = kick * (1.0 - 0.4 * seam)[:, None]
            height = np.clip((np.mod(z - KICK_WALL, PANE)) / PANE, 0.0, 1.0)
            glass = np.array([0.62, 0.70, 0.74], dtype=np.float32) * (0.85 + 0.25 * height + 0.05 * self.pane_pattern(local * 0.5))[:, None]
            c = np.where((z < KICK_WALL)[:, None], kick, glass)
            bar = (z >= KICK_WALL) & ((np.minimum(a, PANE - a) < 0.02) | (np.mod(z - KICK_WALL, PANE) < 0.03))
            c = np.where(bar[:, None], np.array([0.80, 0.81, 0.82], dtype=np.float32), c)  # aluminium glazing bars
            p_local = np.mod(along + 0.5 * POST, POST)
            post = np.minimum(p_local, POST - p_local) < 0.04
            c = np.where(post[:, None], np.array([0.36, 0.38, 0.40], dtype=np.float32), c)
            for pipe_z in (0.35, 0.55):  # heating pipes: bright tops, dark undersides
                w = np.abs(z - pipe_z) < 0.03
                pipe = np.array([0.58, 0.58, 0.60], dtype=np.float32) * (0.6 + 0.4 * np.clip((z - pipe_z) / 0.03 + 0.5, 0, 1))[:, None]
                c = np.where(w[:, None], pipe, c)
            out[wall] = c
        return out.clip(0.0, 1.0)

    def normals(self, points: np.ndarray, kind: np.ndarray) -> np.ndarray:
        """Floor: +z; walls: pointing into the room."""
        n = np.zeros((len(points), 3))
        n[kind == HIT_FLOOR, 2] = 1.0
        on_x = np.abs(np.abs(points[:, 0]) - self.half_x) < 1e-3
        wall = kind == HIT_WALL
        n[wall & on_x, 0] = -np.sign(points[wall & on_x, 0])
        n[wall & ~on_x, 1] = -np.sign(points[wall & ~on_x, 1])
        return n


def build_surroundings(
    kind: str, seed: int, orbit_radius: float, plant: Plant, texture: str = "random", neighbour_distance: float = 0.0
) -> Surroundings:
    """The room and the neighbours for a target plant orbited at ``orbit_radius`` (metres).

    ``texture="regular"``: see :func:`regular_surroundings`. Otherwise (random):

    Rows at ``y = +-row`` with ``row >= orbit_radius + plant radius + 0.3`` (no camera inside a neighbour)
    and at least 1.6 m; plants 1.4-1.7 m apart along the row; walls 1-1.8 m beyond the farthest plant
    or camera, 2.4-3.7 m from the target along the axes. ``neighbour_distance`` > 0 sets ``row`` (the rows may
    then stand inside the orbit: a camera walking between plants).
    """
    if texture not in TEXTURES:
        raise ValueError(f"unknown background texture {texture!r}")
    if texture == "regular":
        return regular_surroundings(seed, orbit_radius, plant)
    rng = np.random.default_rng([seed, 12])
    _, reach = plant.bounding_sphere()
    row = max(rng.uniform(1.6, 1.9), orbit_radius + reach + 0.3)
    if neighbour_distance > 0:
        row = neighbour_distance
    spacing = rng.uniform(1.4, 1.7)
    neighbours = []
    positions = [(x, row) for x in (-spacing, 0.0, spacing)] + [(x, -row) for x in (-0.5 * spacing, 0.5 * spacing)]
    for k, (x, y) in enumerate(positions):
        nb_seed = int(np.random.SeedSequence([seed, 12, k]).generate_state(1)[0] % 1_000_000)
        offset = np.array([x + rng.uniform(-0.12, 0.12), y + rng.uniform(-0.1, 0.1), 0.0])
        neighbours.append(Neighbour(build_plant(kind, nb_seed), nb_seed, offset))
    half_x = max(orbit_radius, spacing) + rng.uniform(1.0, 1.8)
    half_y = row + rng.uniform(1.0, 1.8)
    return Surroundings(half_x=float(half_x), half_y=float(half_y), wall_height=float(rng.uniform(2.4, 3.0)), neighbours=neighbours, seed=seed)


def regular_surroundings(seed: int, orbit_radius: float, plant: Plant) -> Surroundings:
    """A greenhouse bay of periodic structure around ``plant``: eight exact copies of it on a square grid.

    Grid pitch ``spacing = TILE ceil(max(1.6, orbit_radius + reach + 0.3) / TILE)`` (no camera inside a
    neighbour; every pot on the same spot of its tile); copies at ``(i, j) spacing`` for
    ``i, j in {-1, 0, 1}`` except the centre; walls ``spacing + 4 TILE`` away on every side (a square
    room), ``2.6`` m high. Same kind, seed and orientation as the target: only their place differs.
    """
    _, reach = plant.bounding_sphere()
    spacing = TILE * float(np.ceil(max(1.6, orbit_radius + reach + 0.3) / TILE - 1e-9))
    neighbours = [
        Neighbour(plant, plant.seed, np.array([i * spacing, j * spacing, 0.0]))
        for j in (1, 0, -1)
        for i in (-1, 0, 1)
        if (i, j) != (0, 0)
    ]
    half = spacing + 4 * TILE
    return Surroundings(half_x=half, half_y=half, wall_height=2.6, neighbours=neighbours, seed=seed, texture="regular")

