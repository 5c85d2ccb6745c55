"""The true surface as a dense point cloud: area-uniform samples of every primitive, minus hidden parts.

Each primitive gets a share of the points proportional to its area (multinomial), sampled uniformly on it;
points buried inside a solid (a capsule joint inside its neighbour, a pedicel inside its fruit, a leaflet
tip through a fruit) or below the soil inside the pot can never be seen and are dropped, so the density
stays uniform on what remains. Colours are the unlit albedo (front side of sheets).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from jaxtyping import Float

from tomato_nerf import point_cloud_io
from tomato_nerf.synth.materials import Materials
from tomato_nerf.synth.plant import PART_POT, PART_SOIL, Plant


@dataclass
class SurfacePoints:
    points: Float[np.ndarray, "n 3"]
    normals: Float[np.ndarray, "n 3"]
    colors: Float[np.ndarray, "n 3"]  # albedo, sRGB in [0, 1]
    part: np.ndarray  # (n,) uint8, see plant.PART_*
    instance: np.ndarray  # (n,) int32: primitive index for fruit (one id per fruit), -1 otherwise


def sample_surface(plant: Plant, count: int, seed: int, materials: Materials | None = None) -> SurfacePoints:
    """About ``count`` points, uniform in area over the surfaces that can be seen from outside."""
    rng = np.random.default_rng([seed, 11])
    materials = materials or Materials(plant, seed)
    groups = plant.groups()
    areas = np.concatenate([g.areas() for g in groups.values()])
    # Over-draw a little: some samples are dropped as hidden, the rest are thinned to ``count``.
    per_prim = rng.multinomial(int(count * 1.2) + 16, areas / areas.sum())
    points, normals, colors, parts, instances, owners = [], [], [], [], [], []
    offset = 0
    for gi, (name, g) in enumerate(groups.items()):
        index = np.repeat(np.arange(g.n), per_prim[offset : offset + g.n])
        offset += g.n
        if len(index) == 0:
            continue
        p, n = g.sample(index, rng)
        colors.append(materials.albedo(name, index, p, np.zeros(len(p), dtype=bool)))
        points.append(p)
        normals.append(np.broadcast_to(n, p.shape))
        parts.append(plant.part_of(name)[index].astype(np.uint8))
        instances.append(index.astype(np.int32) if name == "fruit" else np.full(len(p), -1, dtype=np.int32))
        owners.append(np.stack([np.full(len(p), gi), index], axis=1))
    points, normals, colors = np.concatenate(points), np.concatenate(normals), np.concatenate(colors)
    parts, instances, owners = np.concatenate(parts), np.concatenate(instances), np.concatenate(owners)

    keep = np.flatnonzero(~_hidden(plant, points, parts, owners))
    if len(keep) > count:
        keep = np.sort(rng.choice(keep, size=count, replace=False))
    n = normals[keep]
    return SurfacePoints(points[keep], n / np.linalg.norm(n, axis=1, keepdims=True), colors[keep], parts[keep], instances[keep])


def _hidden(plant: Plant, points: np.ndarray, parts: np.ndarray, owners: np.ndarray) -> np.ndarray:
    """Points strictly inside a solid other than their own, or under the soil inside the pot."""
    soil_z = float(plant.soil.centers[0, 2])
    below = points[:, 2] < soil_z
    below &= np.linalg.norm(points[:, :2], axis=1) < plant.pot.radius_at(0, np.clip(points[:, 2], 0, None)) + 1e-9
    hidden = below & (parts != PART_POT) & (parts != PART_SOIL)
    order = np.argsort(points[:, 2])  # candidates of a solid: the slab of points within its z range
    z_sorted = points[order, 2]
    for gi, g in enumerate(plant.groups().values()):
        if not g.solid:
            continue
        centers, radii = g.bounding_spheres()
        lo = np.searchsorted(z_sorted, centers[:, 2] - radii)
        hi = np.searchsorted(z_sorted, centers[:, 2] + radii)
        for i in range(g.n):
            near = order[lo[i] : hi[i]]
            near = near[~((owners[near, 0] == gi) & (owners[near, 1] == i))]
            hidden[near[g.inside(i, points[near])]] = True
    return hidden


def write_ply(path: Path, cloud: SurfacePoints) -> None:
    """PLY with float xyz and normals, uchar RGB (albedo), ``part`` (uchar) and ``instance`` (int)."""
    point_cloud_io.write_ply(
        path,
        cloud.points,
        cloud.colors,
        normals=cloud.normals,
        part=np.asarray(cloud.part, dtype=np.uint8),
        instance=np.asarray(cloud.instance, dtype=np.int32),
    )


def read_ply(path: Path) -> SurfacePoints:
    """Read back a file written by :func:`write_ply`."""
    cloud = point_cloud_io.read_ply(path)
    return SurfacePoints(
        points=cloud.points,
        normals=cloud.attributes["normals"].astype(np.float64),
        colors=cloud.colors / 255.0,
        part=cloud.attributes["part"].astype(np.uint8),
        instance=cloud.attributes["instance"].astype(np.int32),
    )
