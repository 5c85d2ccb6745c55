"""The plant's structure from its cloud: the main stem, the nodes where leaves and trusses leave it, each leaf.

In the plant frame (z up, ground z = 0, metres when metric):

1. *Voxels*: the cloud on a grid of edge ``voxel``; a voxel's centre is the mean of its points. Voxels whose
   centres lie within 1.8 edges (26-neighbours, and the means' jitter) are joined, weighted by their distance.
2. *Root*: the pot is wide and the stem thin: going up from the ground in slices of ``slice_height`` through
   the points within ``root_search`` of the axis of what stands on the ground (the median of the lowest slice),
   the first two slices in a row whose points lie within ``stem_max_width`` across (twice the 90th percentile of
   their distance to the slice's median) hold the stem above the soil; the root is that slice's lowest central
   point, and the stem starts below it on the highest point within ``tube_radius`` of it (the soil). Voxels below it (the pot)
   leave the graph.
3. *Main stem*: the shortest path (Dijkstra) from the root to the highest voxel it reaches, the head; its length
   is the arc length of the path smoothed over ``smooth_voxels`` voxels.
4. *Organs*: in the shortest-path tree from the root, every voxel off the stem hangs from the stem voxel its
   path leaves the stem at. Branches leaving within ``node_merge`` of each other along the stem are one organ;
   an organ reaching less than ``min_organ_length`` from its node (geodesic) is the stem's own surface or noise.
   An organ whose points lie on the given fruit for at least ``truss_fruit_share`` is a truss, any other a leaf
   (a fruit hanging among a lower leaf's leaflets joins that leaf's part, and does not make it a truss). A leaf's length is its geodesic reach from the node,
   the path along the rachis to the farthest leaflet tip.
5. *Leaf area* (one-sided): each point stands for the sheet around it, pi r_k^2 / k with r_k the distance to its
   k-th neighbour (``area_neighbours``; a density estimate that holds whatever the sheet's orientation and the
   cloud's spacing), r_k capped at twice the median so that edge points and strays do not count double; the points
   of the rachis and petiolules, whose neighbours spread along a line, are not blade. A voxel
   count is not: points sample a tilted sheet's voxels unevenly (a 45-degree sheet counted half its area).
6. *Stem diameter* ``diameter_below_head`` below the head: a circle fitted by RANSAC (inliers within
   ``diameter_inlier``) to the points of a ``diameter_slab`` thick slice within ``diameter_search`` of the stem's
   axis there: a petiole leaving the stem in that slice is not circle.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional, Sequence

import numpy as np
from jaxtyping import Float
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree
from skimage.measure import CircleModel, ransac

from tomato_nerf.traits.options import StructureOptions, fmt_number, fmt_share


@dataclass(frozen=True)
class Organ:
    """A leaf or a truss where it leaves the main stem."""

    kind: str
    """``leaf`` or ``truss``."""
    node_height: float
    """z of its node on the stem."""
    node_arc: float
    """Arc length of the stem from the root to its node."""
    length: float
    """Geodesic reach from its node (a leaf's length)."""
    area: float = 0.0
    """One-sided blade area (leaves)."""
    points: int = 0


@dataclass(frozen=True)
class PlantStructure:
    """The main stem and its organs (lowest first)."""

    stem_length: float
    stem_base: Float[np.ndarray, " 3"]
    head: Float[np.ndarray, " 3"]
    stem_path: Float[np.ndarray, "k 3"]
    """The smoothed main stem, root to head."""
    organs: List[Organ] = field(default_factory=list)
    stem_diameter: Optional[float] = None
    """At ``diameter_below_head`` below the head; None where too few points lie round the axis there."""

    @property
    def leaves(self) -> List[Organ]:
        return [organ for organ in self.organs if organ.kind == "leaf"]

    def grown_leaf_count(self, min_length: float) -> int:
        """Leaves at least ``min_length`` long (what a grower counts)."""
        return sum(leaf.length >= min_length for leaf in self.leaves)

    @property
    def internodes(self) -> List[float]:
        """Arc lengths between consecutive leaf nodes."""
        arcs = [leaf.node_arc for leaf in self.leaves]
        return [b - a for a, b in zip(arcs[:-1], arcs[1:])]


def voxel_centres(points: Float[np.ndarray, "n 3"], edge: float) -> tuple:
    """(centres (m, 3), voxel index of every point (n,)): the mean of each occupied voxel's points."""
    keys = np.floor(points / edge).astype(np.int64)
    _, inverse = np.unique(keys, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    counts = np.bincount(inverse).astype(np.float64)
    centres = np.stack([np.bincount(inverse, weights=points[:, k]) for k in range(3)], axis=1) / counts[:, None]
    return centres, inverse


def find_root(points: Float[np.ndarray, "n 3"], options: StructureOptions) -> Optional[np.ndarray]:
    """Where the stem leaves the soil (step 2), or None when no slice is narrow enough."""
    low, high = float(points[:, 2].min()), float(points[:, 2].max())
    base_xy = np.median(points[points[:, 2] <= low + options.slice_height, :2], axis=0)
    column = points[np.linalg.norm(points[:, :2] - base_xy, axis=1) <= options.root_search]
    edges = np.arange(low, high, options.slice_height)
    slices = [column[(column[:, 2] >= bottom) & (column[:, 2] < bottom + options.slice_height)] for bottom in edges]
    narrow = [len(inside) >= 3 and 2.0 * float(np.percentile(
        np.linalg.norm(inside[:, :2] - np.median(inside[:, :2], axis=0), axis=1), 90)) < options.stem_max_width
        for inside in slices]
    for k in range(len(edges) - 1):
        if narrow[k] and narrow[k + 1]:
            inside = slices[k]
            centre = np.median(inside[:, :2], axis=0)
            return inside[np.argmin(np.linalg.norm(inside[:, :2] - centre, axis=1) + np.abs(inside[:, 2] - edges[k]))]
    return None


def _graph(centres: np.ndarray, edge: float):
    pairs = cKDTree(centres).query_pairs(1.8 * edge, output_type="ndarray")
    weights = np.linalg.norm(centres[pairs[:, 0]] - centres[pairs[:, 1]], axis=1)
    n = len(centres)
    return coo_matrix((weights, (pairs[:, 0], pairs[:, 1])), shape=(n, n)).tocsr()


def _smoothed(path: np.ndarray, window: int) -> np.ndarray:
    if len(path) <= window or window <= 1:
        return path
    kernel = np.ones(window) / window
    padded = np.concatenate([np.repeat(path[:1], window // 2, axis=0), path, np.repeat(path[-1:], window // 2, axis=0)])
    smooth = np.stack([np.convolve(padded[:, k], kernel, mode="valid") for k in range(3)], axis=1)[: len(path)]
    smooth[0], smooth[-1] = path[0], path[-1]  # the root and the head stay where they are
    return smooth


def _arc(path: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])


def sheet_area(points: Float[np.ndarray, "n 3"], neighbours: int = 8, shape_neighbours: int = 16,
               max_linearity: float = 0.8) -> float:
    """One-sided area of the sheet ``points`` sample (step 5): sum over points of pi r_k^2 / k, leaving out the
    points of stalks (their ``shape_neighbours`` spread along one line: (l1 - l2) / l1 > ``max_linearity``, l the
    eigenvalues of their covariance)."""
    if len(points) <= max(neighbours, shape_neighbours):
        return 0.0
    tree = cKDTree(points)
    reach = tree.query(points, neighbours + 1)[0][:, -1]
    reach = np.minimum(reach, 2.0 * np.median(reach))
    near = points[tree.query(points, shape_neighbours)[1]]
    spread = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", near - near.mean(axis=1, keepdims=True),
                                          near - near.mean(axis=1, keepdims=True)))[:, ::-1]
    linear = (spread[:, 0] - spread[:, 1]) > max_linearity * np.maximum(spread[:, 0], 1e-30)
    return float(np.pi * np.sum(reach[~linear] ** 2) / neighbours)


def stem_diameter(points: np.ndarray, path: np.ndarray, height: float, options: StructureOptions) -> Optional[float]:
    """Diameter of the circle fitted to the stem's points at ``height`` (step 6)."""
    axis_xy = path[np.argmin(np.abs(path[:, 2] - height)), :2]
    slab = points[(np.abs(points[:, 2] - height) <= 0.5 * options.diameter_slab)
                  & (np.linalg.norm(points[:, :2] - axis_xy, axis=1) <= options.diameter_search)]
    if len(slab) < 10:
        return None
    model, inliers = ransac(slab[:, :2], CircleModel, min_samples=3, residual_threshold=options.diameter_inlier,
                            max_trials=200, rng=0)
    if model is None or inliers is None or inliers.sum() < 10:
        return None
    return 2.0 * float(model.radius if hasattr(model, "radius") else model.params[2])  # skimage < 0.26: params


def plant_structure(
    points: Float[np.ndarray, "n 3"],
    fruit_centres: Sequence[np.ndarray] = (),
    fruit_radii: Sequence[float] = (),
    options: StructureOptions = StructureOptions(),
) -> Optional[PlantStructure]:
    """The main stem, its nodes and leaves from the plant's cloud (module docstring); None without a stem."""
    root = find_root(points, options)
    if root is None:
        return None
    below = points[(points[:, 2] < root[2]) & (np.linalg.norm(points[:, :2] - root[:2], axis=1) <= options.tube_radius)]
    soil = np.array([root[0], root[1], float(np.max(below[:, 2]))]) if len(below) else root
    points = points[points[:, 2] >= root[2]]
    centres, inverse = voxel_centres(points, options.voxel)
    start = int(np.argmin(np.linalg.norm(centres - root, axis=1)))
    graph = _graph(centres, options.voxel)
    distance, predecessor = dijkstra(graph, directed=False, indices=start, return_predecessors=True)
    reached = np.isfinite(distance)
    head = int(np.flatnonzero(reached)[np.argmax(centres[reached, 2])])
    chain = [head]
    while chain[-1] != start:
        chain.append(int(predecessor[chain[-1]]))
    chain = chain[::-1]
    path = np.concatenate([soil[None], _smoothed(centres[chain], options.smooth_voxels)])
    arc = _arc(path)
    organs = _organs(points, centres, inverse, graph, path, arc, fruit_centres, fruit_radii, options)
    diameter = stem_diameter(points, path, float(path[-1, 2]) - options.diameter_below_head, options)
    return PlantStructure(stem_length=float(arc[-1]), stem_base=path[0], head=path[-1], stem_path=path, organs=organs,
                          stem_diameter=diameter)


def _organs(points, centres, inverse, graph, path, arc, fruit_centres, fruit_radii,
            options: StructureOptions) -> List[Organ]:
    """Step 4: what leaves the stem's tube, split by where it touches the tube, the short ones dropped."""
    stem_tree = cKDTree(path)
    gap, nearest = stem_tree.query(centres)
    tube = gap <= options.tube_radius
    outside = np.flatnonzero(~tube)
    if len(outside) == 0:
        return []
    # contacts: outside voxels joined to a tube voxel; their place along the stem
    coo = graph.tocoo()
    rows, cols = np.concatenate([coo.row, coo.col]), np.concatenate([coo.col, coo.row])
    touching = tube[cols] & ~tube[rows]
    contact = np.unique(rows[touching])
    contact = contact[arc[nearest[contact]] >= options.node_merge]  # the soil round the stem's foot
    if len(contact) == 0:
        return []
    order = np.argsort(arc[nearest[contact]])
    contact = contact[order]
    groups = np.split(contact, np.flatnonzero(np.diff(arc[nearest[contact]]) > options.node_merge) + 1)
    keep = ~tube
    sub = graph[keep][:, keep]
    local = -np.ones(len(centres), dtype=np.int64)
    local[outside] = np.arange(len(outside))
    reach = np.stack([dijkstra(sub, directed=False, indices=local[group], min_only=True) for group in groups])
    owner = np.argmin(reach, axis=0)
    reached = np.isfinite(reach.min(axis=0))
    fruit_centres = np.asarray(fruit_centres, dtype=np.float64).reshape(-1, 3)
    fruit_radii = np.asarray(fruit_radii, dtype=np.float64).reshape(-1)
    on_fruit = np.zeros(len(points), dtype=bool)
    for centre, radius in zip(fruit_centres, fruit_radii):
        on_fruit |= np.linalg.norm(points - centre, axis=1) <= radius + options.voxel
    organs = []
    for k, group in enumerate(groups):
        members = outside[reached & (owner == k)]
        if len(members) == 0:
            continue
        length = float(reach[k, local[members]].max()) + options.tube_radius
        if length < options.min_organ_length:
            continue
        node = nearest[group]
        member_points = np.isin(inverse, members)
        kind = "truss" if on_fruit[member_points].mean() >= options.truss_fruit_share else "leaf"
        area = sheet_area(points[member_points & ~on_fruit], options.area_neighbours) if kind == "leaf" else 0.0
        organs.append(Organ(kind=kind, node_height=float(np.median(path[node, 2])), node_arc=float(np.median(arc[node])),
                            length=length, area=area, points=int(member_points.sum())))
    return organs


def structure_method(options: StructureOptions) -> str:
    """How the structure traits were estimated (traits.json's ``estimates``), from the ``options`` that ran."""
    return (f"main stem: shortest path over a {fmt_number(100 * options.voxel)} cm voxel graph of the cloud from where it "
            f"narrows below {fmt_number(100 * options.stem_max_width)} cm above the pot to the highest point, its length "
            f"along the path; leaves and trusses: what leaves a {fmt_number(100 * options.tube_radius)} cm tube round "
            f"the stem, split by where it touches the tube, a truss when {fmt_share(options.truss_fruit_share)} of its "
            "points lie on found fruit; leaf length: geodesic reach from the node; one-sided leaf area: sum of pi r_k^2 / k over the leaf's points "
            f"(k = {options.area_neighbours}); stem diameter: a circle fitted by RANSAC to the stem's points "
            f"{fmt_number(100 * options.diameter_below_head)} cm below the head. First stage: checked on synthetic "
            "plants' true surfaces, not yet on trained clouds")
