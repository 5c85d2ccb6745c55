"""A printed ArUco marker lying flat on the ground beside the pot (``tomato-nerf synth --marker-size S``).

The print is a square sheet on the plane ``z = 0`` (the ground the pot stands on): the marker's
``cells x cells`` bitmap (``cells = markerSize + 2``, one cell of black border each side, drawn by
``cv2.aruco.generateImageMarker`` at one pixel per cell) covers the black square of side ``size``, and a
white margin of ``margin_cells`` cells surrounds it, as on a real print. It is ray-cast like the plant:
a ray ``o + t d`` meets the plane at ``t = -o_z / d_z``; the hit ``p`` has marker coordinates (in cells,
from the black square's top-left corner)

    u = ((p - c) . e_u / size + 1/2) cells,    v = ((p - c) . e_v / size + 1/2) cells,

with ``e_u = (cos a, sin a, 0)`` (the bitmap's columns) and ``e_v = (sin a, -cos a, 0)`` (its rows, so that
the print reads correctly seen from above). Inside the black square the albedo is the bitmap's cell
``(floor v, floor u)`` (ink or paper); in the margin it is paper. Sub-pixel rays average the crisp cell
edges (anti-aliasing with ``--supersample``). The marker is not plant: masks, depth and the truth files
stay the plant's.

:func:`place_marker` puts it where most orbit views see it whole: candidates around the pot, each scored
by the number of views in which all of the sheet lies in the frame, is not hidden by the plant (coarse
ray cast) and is in sunlight (the plant's shadow map); the orbit is then fitted to the plant and the sheet.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from jaxtyping import Float

from tomato_nerf.synth.cameras import PinholeCamera
from tomato_nerf.synth.lighting import ShadowMap, sun_direction
from tomato_nerf.synth.plant import Plant
from tomato_nerf.synth.raycast import PinholeGrid, cast, coarse_camera

MARKER_DICTIONARY = "DICT_4X4_50"  # the default of process-data's --marker-dictionary
PAPER = np.array([0.86, 0.86, 0.84], dtype=np.float32)  # sRGB albedo of the print's white
INK = np.array([0.05, 0.05, 0.05], dtype=np.float32)  # sRGB albedo of its black
MAX_MARKER_SIZE = 0.5  # m


def dictionary_size(dictionary: str = MARKER_DICTIONARY) -> int:
    """Number of marker ids in a cv2.aruco dictionary."""
    return int(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)).bytesList.shape[0])


MARGIN_CELLS = 2.0
"""White paper around the black square, in cells: a real print's margin (one cell leaves a small marker's edge
without a bright plateau, and its sides are found short)."""


@dataclass
class GroundMarker:
    """One printed marker on ``z = 0``: black square of side ``size`` (m) centred at ``centre``, turned by
    ``angle`` (radians) about +z, with ``margin_cells`` cells of white paper around it."""

    size: float
    marker_id: int
    centre: Float[np.ndarray, "3"]
    angle: float
    dictionary: str = MARKER_DICTIONARY
    margin_cells: float = MARGIN_CELLS
    bits: np.ndarray = field(init=False, repr=False)  # (cells, cells) bool, True = paper

    def __post_init__(self):
        aruco = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        self.cells = int(aruco.markerSize) + 2
        image = cv2.aruco.generateImageMarker(aruco, int(self.marker_id), self.cells, borderBits=1)
        self.bits = image > 127
        self.centre = np.array([self.centre[0], self.centre[1], 0.0], dtype=float)
        self.e_u = np.array([np.cos(self.angle), np.sin(self.angle), 0.0])
        self.e_v = np.array([np.sin(self.angle), -np.cos(self.angle), 0.0])

    @property
    def sheet_half(self) -> float:
        """Half the side of the whole print (black square plus margins), metres."""
        return 0.5 * self.size * (1.0 + 2.0 * self.margin_cells / self.cells)

    @property
    def bounding_radius(self) -> float:
        return float(np.sqrt(2.0) * self.sheet_half)

    def corners(self) -> Float[np.ndarray, "4 3"]:
        """The black square's corners in OpenCV's order (top-left, top-right, bottom-right, bottom-left of the
        bitmap): ``c + (-+h) e_u + (-+h) e_v``, ``h = size / 2``."""
        h = 0.5 * self.size
        signs = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
        return self.centre + h * (signs[:, :1] * self.e_u + signs[:, 1:] * self.e_v)

    def sheet_corners(self) -> Float[np.ndarray, "4 3"]:
        """Corners of the whole print (the margins' outer edge), same order."""
        signs = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
        return self.centre + self.sheet_half * (signs[:, :1] * self.e_u + signs[:, 1:] * self.e_v)

    def intersect(self, origin: np.ndarray, directions: Float[np.ndarray, "n 3"]) -> Float[np.ndarray, " n"]:
        """Ray parameter of the hit with the sheet (``inf`` where the ray misses it or runs upwards)."""
        o = np.broadcast_to(np.asarray(origin, dtype=float), directions.shape)
        down = directions[:, 2] < 0.0
        t = np.full(len(directions), np.inf)
        t[down] = -o[down, 2] / directions[down, 2]
        t[t < 0.0] = np.inf
        hit = np.isfinite(t)
        rel = o[hit] + t[hit, None] * directions[hit] - self.centre
        inside = (np.abs(rel @ self.e_u) <= self.sheet_half) & (np.abs(rel @ self.e_v) <= self.sheet_half)
        t[np.flatnonzero(hit)[~inside]] = np.inf
        return t

    def albedo(self, points: Float[np.ndarray, "n 3"]) -> Float[np.ndarray, "n 3"]:
        """sRGB albedo of points on the sheet: the bitmap's cell inside the black square, paper outside."""
        rel = np.asarray(points, dtype=float) - self.centre
        u = (rel @ self.e_u / self.size + 0.5) * self.cells
        v = (rel @ self.e_v / self.size + 0.5) * self.cells
        col, row = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
        inside = (col >= 0) & (col < self.cells) & (row >= 0) & (row < self.cells)
        paper = np.ones(len(rel), dtype=bool)
        paper[inside] = self.bits[row[inside], col[inside]]
        return np.where(paper[:, None], PAPER, INK)

    def describe(self) -> dict:
        """What ``scene.json`` records (metres, scene frame)."""
        return {
            "dictionary": self.dictionary,
            "id": int(self.marker_id),
            "size": float(self.size),
            "margin_cells": float(self.margin_cells),
            "centre": self.centre.tolist(),
            "angle_deg": float(np.degrees(self.angle)),
            "corners": self.corners().tolist(),
            "corner_order": "OpenCV's: top-left, top-right, bottom-right, bottom-left of the marker's black square",
            "sheet_corners": self.sheet_corners().tolist(),
        }


def views_seeing_marker(marker: GroundMarker, plant: Plant, cameras: list[PinholeCamera], coarse_res: int = 96) -> tuple[int, float]:
    """(number of ``cameras`` that see the whole sheet, their mean projected sheet area in coarse pixels^2).

    A view sees it when the sheet's 4 corners project at least 1 px inside the frame and no pixel of it (one
    ray per pixel of a copy of the camera at most ``coarse_res`` px wide) is hidden by the plant.
    """
    coarse = [coarse_camera(c, coarse_res) for c in cameras]
    groups = list(plant.groups().values())
    return _sheet_views(marker, [cast(groups, PinholeGrid(c, 1)).t for c in coarse], coarse)


def _sheet_views(marker: GroundMarker, plant_t: list, cameras: list[PinholeCamera]) -> tuple[int, float]:
    seen, area = 0, 0.0
    corners = marker.sheet_corners()
    for camera, t_plant in zip(cameras, plant_t):
        u, v, z = camera.project(corners)
        if np.any(z <= 0) or u.min() < 1 or v.min() < 1 or u.max() > camera.width - 1 or v.max() > camera.height - 1:
            continue
        grid = PinholeGrid(camera, 1)
        origin, dirs = grid.rays_at(np.arange(grid.shape[0] * grid.shape[1]))
        t = marker.intersect(origin, dirs)
        on = np.isfinite(t)
        if not on.any() or np.any(t_plant.reshape(-1)[on] < t[on]):
            continue
        seen += 1
        area += float(on.sum())
    return seen, (area / seen if seen else 0.0)


def place_marker(
    plant: Plant,
    cameras: list[PinholeCamera],
    size: float,
    marker_id: int = 0,
    dictionary: str = MARKER_DICTIONARY,
    coarse_res: int = 96,
    margin_cells: float = MARGIN_CELLS,
) -> GroundMarker:
    """The marker beside the pot where most of ``cameras`` see all of it.

    Candidates: 16 azimuths ``phi`` around the pot's axis (the origin) at two distances
    ``r = R_pot + sheet_half sqrt(2) + g``, ``g = 0.04`` and ``0.08`` m, turned by ``phi + 20 deg``. A
    candidate should lie in sunlight (every point of a 9 x 9 grid over the sheet lit in the plant's
    :class:`~tomato_nerf.synth.lighting.ShadowMap`); its score is the number of views in which the whole
    sheet is in the frame and unhidden (:func:`views_seeing_marker`), ties broken by the larger projected area.
    The scene then frames the cameras on the plant and the sheet together (``make_scene``), so views from the
    marker's side keep it in the frame too.
    """
    coarse = [coarse_camera(c, coarse_res) for c in cameras]
    groups = list(plant.groups().values())
    plant_t = [cast(groups, PinholeGrid(c, 1)).t for c in coarse]
    shadow = ShadowMap(plant, sun_direction(), 256)
    pot_radius = float(max(plant.pot.r_bottom[0], plant.pot.r_top[0]))
    probe = GroundMarker(size, marker_id, np.zeros(3), 0.0, dictionary, margin_cells)
    best, best_key = None, None
    for gap in (0.04, 0.08):
        distance = pot_radius + probe.bounding_radius + gap
        for phi in np.radians(np.arange(16) * 22.5):
            centre = np.array([distance * np.cos(phi), distance * np.sin(phi), 0.0])
            marker = GroundMarker(size, marker_id, centre, float(phi + np.radians(20.0)), dictionary, margin_cells)
            s = np.linspace(-1.0, 1.0, 9) * marker.sheet_half
            su, sv = np.meshgrid(s, s)
            grid_points = marker.centre + su.reshape(-1, 1) * marker.e_u + sv.reshape(-1, 1) * marker.e_v
            lit = bool(np.all(shadow.visibility(grid_points) >= 1.0))
            seen, area = _sheet_views(marker, plant_t, coarse)
            key = (lit, seen, area)
            if best_key is None or key > best_key:
                best, best_key = marker, key
    return best
