"""The greenhouse round the target plant, as meshes: a concrete path, the row's heating pipes, neighbouring
plants of other seeds in their pots, gutters and the glass roof's frame, and printed ArUco markers on the floor.

The row runs along x through the target (at the origin); neighbours stand in the row at ``row_spacing`` and in
the next rows at ``row_distance`` either side. Two heating pipes (the rail of a pipe-rail trolley) run along each
row 0.1 m above the floor, ``pipe_gap`` apart, interrupted round the target where the grower stands to film.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Tuple

import cv2
import numpy as np

from benchmarks.cycles_world.plant import Mesh, build_plant, tube
from tomato_nerf.synth.marker import MARKER_DICTIONARY  # process-data's default --marker-dictionary


@dataclass(frozen=True)
class GreenhouseOptions:
    row_spacing: float = 1.8
    """Distance (m) from the target to the next plants of its own row (beyond the orbit: the grower walks round)."""
    row_distance: float = 2.6
    """Distance (m) from the target's row to the next rows, either side."""
    neighbours_per_row: int = 3
    """Neighbours either side of the target in every row (0: the target alone in the house)."""
    pipe_gap: float = 0.55
    pipe_radius: float = 0.026
    roof_height: float = 4.0
    gutter_height: float = 3.2


def box(low: np.ndarray, high: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """An axis-aligned box's 8 corners and 12 triangles."""
    x0, y0, z0 = low
    x1, y1, z1 = high
    vertices = np.array([[x0, y0, z0], [x1, y0, z0], [x1, y1, z0], [x0, y1, z0],
                         [x0, y0, z1], [x1, y0, z1], [x1, y1, z1], [x0, y1, z1]], dtype=float)
    faces = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                      [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]], dtype=np.int64)
    return vertices, faces


def quad(corners: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    return np.asarray(corners, dtype=float), np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)


def greenhouse(kind: str, seed: int, options: GreenhouseOptions = GreenhouseOptions()) -> List[Mesh]:
    """Every mesh round the target (module docstring); none is the target plant."""
    rng = np.random.default_rng([seed, 91])
    meshes: List[Mesh] = []
    v, f = quad([[-12, -12, 0], [12, -12, 0], [12, 12, 0], [-12, 12, 0]])
    meshes.append(Mesh("floor", v, f, "floor", "floor", target=False))
    rows = [0.0, -options.row_distance, options.row_distance]
    for row in rows:
        for side in (-1.0, 1.0):
            y = row + side * options.pipe_gap / 2
            for x0, x1 in ([(-12.0, -1.6), (1.6, 12.0)] if row == 0.0 else [(-12.0, 12.0)]):
                line = np.array([[x0, y, 0.1], [x1, y, 0.1]])
                v, f = tube(line, np.full(2, options.pipe_radius), sides=12)
                meshes.append(Mesh(f"pipe_{row:+.1f}_{side:+.0f}_{x0:+.0f}", v, f, "pipe", "pipe", target=False))
        v, f = box(np.array([-12, row - 0.12, options.gutter_height]), np.array([12, row + 0.12, options.gutter_height + 0.12]))
        meshes.append(Mesh(f"gutter_{row:+.1f}", v, f, "metal", "gutter", target=False))
    for k, x in enumerate(np.arange(-10.0, 10.1, 2.5)):
        v, f = box(np.array([x - 0.03, -12, options.roof_height - 0.05]), np.array([x + 0.03, 12, options.roof_height]))
        meshes.append(Mesh(f"roof_bar_{k}", v, f, "metal", "roof", target=False))
    v, f = quad([[-12, -12, options.roof_height], [-12, 12, options.roof_height], [12, 12, options.roof_height],
                 [12, -12, options.roof_height]])
    meshes.append(Mesh("roof_glass", v, f, "glass", "roof", target=False))
    count = 0
    for row in rows if options.neighbours_per_row > 0 else []:
        for k in range(-options.neighbours_per_row, options.neighbours_per_row + 1):
            if row == 0.0 and k == 0:
                continue
            x = k * options.row_spacing + (0.0 if row == 0.0 else rng.uniform(-0.3, 0.3))
            neighbour = build_plant(kind, seed * 100 + 1 + count, offset=np.array([x, row, 0.0]), target=False)
            for mesh in neighbour.meshes:
                mesh.name = f"n{count}_{mesh.name}"
            meshes += neighbour.meshes
            count += 1
    return meshes


def marker_bitmap(marker_id: int, dictionary: str = MARKER_DICTIONARY, margin_cells: int = 2, px_per_cell: int = 16):
    """The print of marker ``marker_id``: its black-bordered bitmap with ``margin_cells`` of white paper round it
    (uint8, 255 paper), and the side of the black square in cells."""
    aruco = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    cells = aruco.markerSize + 2
    bits = cv2.aruco.generateImageMarker(aruco, marker_id, cells * px_per_cell)
    page = np.full(((cells + 2 * margin_cells) * px_per_cell,) * 2, 255, np.uint8)
    m = margin_cells * px_per_cell
    page[m:m + cells * px_per_cell, m:m + cells * px_per_cell] = bits
    return page, cells, margin_cells


def marker_sheet(size: float, centre: np.ndarray, angle: float, cells: int, margin_cells: int) -> tuple:
    """(sheet corners on the floor 1 mm up, counter-clockwise from the print's top-left; the black square's corners
    in the order cv2.aruco reports them: top-left, top-right, bottom-right, bottom-left)."""
    half_sheet = size / 2 * (cells + 2 * margin_cells) / cells
    e_u = np.array([np.cos(angle), np.sin(angle), 0.0])  # the print's columns
    e_v = np.array([np.sin(angle), -np.cos(angle), 0.0])  # its rows (reads right seen from above)
    lift = np.array([0.0, 0.0, 0.001])
    corner = lambda a, b, half: centre + lift + (a * e_u + b * e_v) * half  # noqa: E731
    sheet = np.array([corner(-1, -1, half_sheet), corner(1, -1, half_sheet), corner(1, 1, half_sheet), corner(-1, 1, half_sheet)])
    square = np.array([corner(-1, -1, size / 2), corner(1, -1, size / 2), corner(1, 1, size / 2), corner(-1, 1, size / 2)])
    return sheet, square - lift
