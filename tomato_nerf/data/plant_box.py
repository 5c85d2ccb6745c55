"""The plant's bounding box: visual hull of the masks, or robust bounds of SfM points (paper IV.A).

Pure tensor functions, no nerfstudio objects, so each step can be tested on a hand-made case.
Cameras follow nerfstudio's convention: ``c2w`` is a 3x4 camera-to-world matrix in OpenGL axes
(x right, y up, the camera looks along -z), and pixel ``(u, v)`` (u along the width, v down the
height, pixel centres at +0.5) sees the direction ``R @ ((u - cx) / fx, -(v - cy) / fy, -1)``.
"""

from __future__ import annotations

from typing import Iterable, Optional, Tuple

import math

import numpy as np
import torch
from jaxtyping import Bool, Float
from scipy.ndimage import distance_transform_edt
from torch import Tensor


def voxel_centres(aabb: Float[Tensor, "2 3"], resolution: int) -> Float[Tensor, "n 3"]:
    """Centres of a ``resolution^3`` grid filling ``aabb``, in x-major (i, j, k) order."""
    axes = [
        aabb[0, d] + (torch.arange(resolution, dtype=torch.float32) + 0.5) * (aabb[1, d] - aabb[0, d]) / resolution
        for d in range(3)
    ]
    grid = torch.stack(torch.meshgrid(*axes, indexing="ij"), dim=-1)
    return grid.reshape(-1, 3)


def mask_distance_map(mask: Bool[Tensor, "h w"]) -> Float[Tensor, "h w"]:
    """Euclidean distance (pixels) from each pixel to the nearest mask pixel (0 on the mask).

    An empty mask gives +inf everywhere.
    """
    mask_np = mask.detach().cpu().numpy().astype(bool)
    if not mask_np.any():
        return torch.full(mask.shape, float("inf"))
    return torch.from_numpy(distance_transform_edt(~mask_np).astype(np.float32))


def carve_hull(
    points: Float[Tensor, "n 3"],
    voxel_radius: float,
    c2ws: Float[Tensor, "c 3 4"],
    intrinsics: Float[Tensor, "c 4"],
    masks: Iterable[Bool[Tensor, "h w"]],
    dilation_px: float = 1.0,
    min_views: int = 1,
    min_view_fraction: float = 0.0,
    max_outside_fraction: float = 0.0,
    near: float = 1e-6,
) -> Tuple[Bool[Tensor, "n"], Float[Tensor, "n"]]:
    """Visual hull by space carving: which voxels lie inside the silhouette of every camera that sees them.

    A camera sees a voxel when the voxel centre is in front of it and projects inside its image.
    The voxel counts as inside the silhouette when the distance from its projected centre to the nearest
    mask pixel is at most its projected half-diagonal ``fx * voxel_radius / depth`` plus
    ``dilation_px`` (so a voxel whose cube touches the silhouette cone is kept: the hull is conservative).

    Args:
        voxel_radius: half the diagonal of one voxel (sqrt(3)/2 x the edge of a cube).
        intrinsics: per camera (fx, fy, cx, cy), in the pixel units of its mask.
        masks: one boolean silhouette per camera (any size), consumed lazily in camera order.
        min_views, min_view_fraction: a voxel seen by fewer than max(min_views, min_view_fraction x cameras)
            cameras is dropped: few views cannot carve it, and the edges of the frusta would otherwise fill
            the box with voxels that only one side of the capture sees.
        max_outside_fraction: tolerated fraction of the seeing cameras that may put the voxel outside their
            silhouette (0 = the classic hull: every camera must agree).
    Returns:
        (occupied, seen_count) per voxel.
    """
    # Single-threaded numpy on contiguous 1-D columns: predictable speed (~5 ms per camera for 64^3 voxels)
    # where torch's thread pool stalls on a busy 2-core machine.
    xyz = points.detach().cpu().double().numpy()
    px, py, pz = (np.ascontiguousarray(xyz[:, d], dtype=np.float32) for d in range(3))
    c2ws_np = c2ws.detach().cpu().double().numpy()
    intrinsics_np = intrinsics.detach().cpu().double().numpy()
    seen = np.zeros(px.shape[0], dtype=np.int32)
    outside = np.zeros(px.shape[0], dtype=np.int32)
    count = 0
    for index, mask in enumerate(masks):
        count += 1
        fx, fy, cx, cy = (float(value) for value in intrinsics_np[index])
        rotation, origin = c2ws_np[index, :3, :3], c2ws_np[index, :3, 3]
        dx, dy, dz = px - np.float32(origin[0]), py - np.float32(origin[1]), pz - np.float32(origin[2])
        # camera coords = R^T (p - t): column j of R dotted with (p - t)
        local_x, local_y, local_z = (
            dx * np.float32(rotation[0, j]) + dy * np.float32(rotation[1, j]) + dz * np.float32(rotation[2, j])
            for j in range(3)
        )
        depth = -local_z
        in_front = depth > near
        inverse_depth = np.float32(1.0) / np.where(in_front, depth, np.float32(1.0))
        col = np.floor(np.float32(cx) + np.float32(fx) * local_x * inverse_depth)
        row = np.floor(np.float32(cy) - np.float32(fy) * local_y * inverse_depth)
        height, width = mask.shape[-2:]
        visible = in_front & (col >= 0) & (col < width) & (row >= 0) & (row < height)
        distances = mask_distance_map(mask.reshape(height, width)).numpy().reshape(-1)
        flat = np.clip(row, 0, height - 1).astype(np.int64) * width + np.clip(col, 0, width - 1).astype(np.int64)
        radius_px = np.float32(max(fx, fy) * voxel_radius) * inverse_depth + np.float32(dilation_px)
        seen += visible
        outside += visible & (distances[flat] > radius_px)
    if count != c2ws.shape[0]:
        raise ValueError(f"carve_hull: {c2ws.shape[0]} cameras but {count} masks")
    needed = max(min_views, math.ceil(min_view_fraction * count - 1e-9))
    occupied = (seen >= needed) & (outside <= max_outside_fraction * seen)
    return torch.from_numpy(occupied), torch.from_numpy(seen.astype(np.float32))


def visual_hull(
    aabb: Float[Tensor, "2 3"],
    resolution: int,
    c2ws: Float[Tensor, "c 3 4"],
    intrinsics: Float[Tensor, "c 4"],
    masks: Iterable[Bool[Tensor, "h w"]],
    dilation_px: float = 1.0,
    min_views: int = 1,
    min_view_fraction: float = 0.0,
    max_outside_fraction: float = 0.0,
) -> Bool[Tensor, "r r r"]:
    """Occupancy of a ``resolution^3`` voxel grid over ``aabb`` (see :func:`carve_hull`), indexed [i, j, k] = (x, y, z)."""
    cell = (aabb[1] - aabb[0]) / resolution
    occupied, _ = carve_hull(
        voxel_centres(aabb, resolution),
        0.5 * float(torch.linalg.norm(cell)),
        c2ws,
        intrinsics,
        masks,
        dilation_px=dilation_px,
        min_views=min_views,
        min_view_fraction=min_view_fraction,
        max_outside_fraction=max_outside_fraction,
    )
    return occupied.reshape(resolution, resolution, resolution)


def occupancy_bounds(occupancy: Bool[Tensor, "r r r"], aabb: Float[Tensor, "2 3"]) -> Optional[Float[Tensor, "2 3"]]:
    """Tight box around the occupied voxels (their full cubes, not only the centres); None when empty."""
    if not bool(occupancy.any()):
        return None
    resolution = torch.tensor(occupancy.shape, dtype=torch.float32)
    cell = (aabb[1] - aabb[0]) / resolution
    indices = torch.nonzero(occupancy).float()
    low = aabb[0] + indices.min(dim=0).values * cell
    high = aabb[0] + (indices.max(dim=0).values + 1.0) * cell
    return torch.stack([low, high])


def percentile_bounds(
    points: Float[Tensor, "n 3"], low_percentile: float = 1.0, high_percentile: float = 99.0
) -> Optional[Float[Tensor, "2 3"]]:
    """Per-axis robust bounds of a point cloud (default 1st-99th percentiles); None for no points."""
    if points.shape[0] == 0:
        return None
    array = points.detach().cpu().numpy().astype(np.float64)
    bounds = np.percentile(array, [low_percentile, high_percentile], axis=0)
    return torch.from_numpy(bounds.astype(np.float32))


def expand_box(
    box: Float[Tensor, "2 3"], margin_fraction: float, clip_to: Optional[Float[Tensor, "2 3"]] = None
) -> Float[Tensor, "2 3"]:
    """Grow each side by ``margin_fraction`` x the box's size along that axis, then clip to ``clip_to``."""
    margin = (box[1] - box[0]) * margin_fraction
    grown = torch.stack([box[0] - margin, box[1] + margin])
    if clip_to is not None:
        grown = torch.stack([torch.maximum(grown[0], clip_to[0]), torch.minimum(grown[1], clip_to[1])])
    return grown


def pixel_footprint(
    camera_origins: Float[Tensor, "c 3"], focal_lengths: Float[Tensor, "c"], centre: Float[Tensor, "3"]
) -> float:
    """Median over cameras of distance(camera, centre) / fx: the world size of one pixel at the object."""
    distances = torch.linalg.norm(camera_origins - centre[None, :], dim=-1)
    return float(torch.median(distances / focal_lengths))
