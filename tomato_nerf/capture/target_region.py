"""Where the target plant is, from the capture's own geometry: the region the cameras orbit, above the ground.

A capture that circles a plant has it on the orbit's axis (camera centres c_i, centroid c, orbit
radius r = mean |c_i - c|, axis n = normal of their best-fit plane, see
:func:`tomato_nerf.capture.sfm_masks.orbit_frame`). Up is the mean of the cameras' own up vectors
(-y of the OpenCV camera in world coordinates: a phone is held upright), and n is oriented along it.

1. The ground: the dominant plane of the SfM points within ``ground_search`` r of the axis
   (RANSAC, open3d's ``segment_plane``, refitted by least squares over its inliers), accepted when its normal
   is within ``max_ground_tilt`` of up, the cameras stand above it, it holds at least ``min_ground_fraction`` of those points, they reach
   ``min_ground_spread`` r from the axis and 90 % of the other points near the axis lie above it (the soil
   surface in the pot is a plane too, with the pot's sides below it).
2. The target's points: reliable SfM points (track >= 3, error <= 3 x median) with radial distance
   rho < ``inner_radius`` r and more than ``min_target_height`` r above the ground.
3. The target box: their 1-99 % extent along the frame (e1, e2, up), grown by ``box_margin`` of its
   size, its floor on the ground plane (the pot stands there); its top raised, when they reach higher, to the
   99th percentile of the points of ``extent_min_track`` views above the grown box's footprint (plus the margin):
   a plant's thin upper leaves are matched in pairs of views.
4. Too few target points but a ground plane (looking down at a plant in front of a textured floor, SIFT's
   matches land on the floor): the box the views frame instead (:func:`viewed_box`) -- ``inner_radius`` r round
   the axis, from the ground up to where the top edges of the views cross the axis. Stereo and the hull carve the
   plant out of it.

Rays are tested against the box by the slab method; the ground plane is an occluder, so a floor
pixel in front of the pot has an empty in-box interval.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Optional, Tuple

import numpy as np
from jaxtyping import Float

from tomato_nerf.capture.sfm_masks import orbit_frame, radial_distance


@dataclass
class TargetRegionOptions:
    """How the target's region is found; lengths are fractions of the orbit radius r."""

    inner_radius: float = 0.55
    """SfM points closer than this to the orbit's axis can be the target (its half-width must be smaller:
    raise it when the camera moved close around a wide plant)."""
    ground_search: float = 1.5
    """Points within this of the axis are searched for the ground plane."""
    ground_tolerance: float = 0.01
    """RANSAC inlier distance of the ground plane."""
    ground_clearance: float = 0.02
    """The box's inside starts at half of this above the ground (floor texture is not the plant)."""
    min_target_height: float = 0.1
    """SfM points count as the target's from this height above the ground: lower ones are the floor's own noise
    and, looking down, leaf edges matched with the floor behind them (up to about 0.1 r above it). The box still
    stands on the ground, so the pot's foot is inside it."""
    max_ground_tilt_deg: float = 25.0
    min_ground_fraction: float = 0.15
    min_ground_spread: float = 0.3
    """The ground's points must reach this far from the axis (90th percentile), and (nearly) every other point
    near the axis must lie above it: a floor around the plant, not the soil surface in its pot."""
    soil_depth: float = 0.03
    """A point more than this below the plane is under it (the pot's sides below its soil surface lie 0.1-0.3
    orbit radii down); floor points just outside the RANSAC tolerance are noise, not 'under' (a downward-looking
    orbit sees the floor round the pot at a few tolerances of SfM noise)."""
    box_margin: float = 0.3
    """Grow the target box by this fraction of its size on every side: thin leaves have few SfM points, fewest in a
    compressed video, so a tight box misses part of the plant. The geometry masks' hull carves what a wider box lets
    in."""
    extent_min_track: int = 2
    """The box's top also covers the points of this many views or more above its footprint (step 3): a plant's thin
    upper leaves are often matched in pairs of views only, and a box of the track-3 points can stop at half the
    plant's height. Only the top: two-view points over the whole extent are noise that widens the box."""
    min_points: int = 30
    """Fewer target points than this: the box the views frame (step 4), or no region without a ground plane."""
    min_turn_deg: float = 120.0
    """The cameras must look from azimuths spanning at least this much, in both where they stand round the axis
    and which way they look (an orbit or arc; a forward-facing capture's cameras stand round their own centroid
    but all look the same way)."""


@dataclass
class TargetRegion:
    """The target's box in the orbit frame and the ground plane (world coordinates, SfM units)."""

    origin: Float[np.ndarray, "3"]
    frame: Float[np.ndarray, "3 3"]
    """Rows e1, e2, up."""
    box_min: Float[np.ndarray, "3"]
    box_max: Float[np.ndarray, "3"]
    ground: Optional[Tuple[np.ndarray, float]]
    """(unit normal pointing up, offset d) with n . x + d = 0 on the ground, or None (no floor seen)."""
    orbit_radius: float
    num_points: int
    clearance: float = 0.0
    """Height above the ground (SfM units) below which nothing counts as inside the box."""
    framed: bool = False
    """The box is the one the views frame (too few target points, step 4), not the target points' extent."""
    target_height: float = 0.0
    """Height above the ground (SfM units) from which SfM points count as the target's."""
    widened: bool = False
    """The box was grown to the target's foliage (:meth:`covering`)."""

    def to_frame(self, points: Float[np.ndarray, "*b 3"]) -> Float[np.ndarray, "*b 3"]:
        return (points - self.origin) @ self.frame.T

    def ground_distance(self, origins: Float[np.ndarray, "n 3"], directions: Float[np.ndarray, "n 3"], lift: float = 0.0) -> np.ndarray:
        """t at which each ray comes down to ``lift`` above the ground, n . (o + t d) + d0 = lift (inf: never, or no ground)."""
        if self.ground is None:
            return np.full(len(directions), np.inf)
        normal, offset = self.ground
        height = origins @ normal + offset - lift
        rate = directions @ normal
        down = rate < 0
        return np.where(down, -height / np.where(down, rate, -1.0), np.inf)

    def ray_interval(
        self, origins: Float[np.ndarray, "n 3"], directions: Float[np.ndarray, "n 3"]
    ) -> Tuple[np.ndarray, np.ndarray]:
        """(t_near, t_far) of each ray x = o + t d inside the box and above the ground (empty: t_far <= t_near).

        Slab method per axis a: t = (box_a - o_a) / d_a; t_far stops ``clearance`` above the ground, so the
        floor under the box never counts as inside it (:meth:`ground_distance`).
        """
        o = self.to_frame(origins)
        d = directions @ self.frame.T
        with np.errstate(divide="ignore", invalid="ignore"):
            safe = np.where(np.abs(d) < 1e-12, 1e-12, d)
            t0 = (self.box_min - o) / safe
            t1 = (self.box_max - o) / safe
        t_near = np.maximum(np.minimum(t0, t1).max(axis=1), 0.0)
        t_far = np.minimum(np.maximum(t0, t1).min(axis=1), self.ground_distance(origins, directions, self.clearance))
        return t_near, t_far

    def voxel_centres(self, resolution: int, grow: float = 0.0) -> Tuple[np.ndarray, np.ndarray]:
        """(frame, world) centres of a ``resolution``^3 grid over the box grown by ``grow`` times its size on
        every side."""
        size = self.box_max - self.box_min
        low, high = self.box_min - grow * size, self.box_max + grow * size
        axes = [low[k] + (high[k] - low[k]) * (np.arange(resolution) + 0.5) / resolution for k in range(3)]
        local = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        return local, self.origin + local @ self.frame

    def voxel_grid(self, edge: float, max_count: int = 128, min_count: int = 16) -> Tuple[np.ndarray, np.ndarray]:
        """(frame, world) centres of a grid over the box whose voxels are about ``edge`` (SfM units) on a side,
        ``min_count``-``max_count`` voxels along each axis."""
        size = self.box_max - self.box_min
        counts = np.clip(np.ceil(size / max(edge, 1e-12)), min_count, max_count).astype(int)
        axes = [self.box_min[k] + size[k] * (np.arange(counts[k]) + 0.5) / counts[k] for k in range(3)]
        local = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        return local, self.origin + local @ self.frame

    def covering(self, points: Float[np.ndarray, "m 3"]) -> "TargetRegion":
        """The box grown, across and up, to the 1-99 % extent of ``points`` (orbit frame): the target's foliage
        reaches past its SfM points (leaf tips have none). No margin beyond it: a box wider than the plant lets
        in floor the pot's colours are then confused with."""
        low, high = np.percentile(points, [1, 99], axis=0)
        box_min, box_max = self.box_min.copy(), self.box_max.copy()
        box_min[:2] = np.minimum(box_min[:2], low[:2])
        box_max = np.maximum(box_max, high)
        return replace(self, box_min=box_min, box_max=box_max, widened=True)

    def record(self) -> dict:
        size = (self.box_max - self.box_min) / self.orbit_radius
        return {
            "box_size_in_orbit_radii": [round(float(v), 3) for v in size],
            "ground_plane": self.ground is not None,
            "target_points": self.num_points,
            "box_from": "views" if self.framed else "target points and foliage" if self.widened else "target points",
        }


def camera_up(rotations: Float[np.ndarray, "n 3 3"]) -> np.ndarray:
    """Mean world direction of the cameras' up (-y of the OpenCV camera; rows of R_cam_from_world)."""
    up = -rotations[:, 1, :].mean(axis=0)
    return up / max(np.linalg.norm(up), 1e-12)


def camera_azimuths(centres: np.ndarray, origin: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """Azimuth (radians) of each camera centre about the axis frame[2] through ``origin``, from frame[0] towards frame[1]."""
    local = (centres - origin) @ frame.T
    return np.arctan2(local[:, 1], local[:, 0])


def azimuth_span_deg(centres: np.ndarray, origin: np.ndarray, frame: np.ndarray) -> float:
    """Largest azimuth interval the camera centres cover around the axis (360 minus the widest empty gap)."""
    angles = np.sort(np.degrees(camera_azimuths(centres, origin, frame)))
    if len(angles) < 2:
        return 0.0
    gaps = np.diff(np.concatenate([angles, angles[:1] + 360.0]))
    return float(360.0 - gaps.max())


def refine_plane(
    points: Float[np.ndarray, "n 3"], normal: Float[np.ndarray, "3"], offset: float, tolerance: float, rounds: int = 5
) -> Tuple[np.ndarray, float, np.ndarray]:
    """(normal, offset, inlier indices) of the total-least-squares plane through the points within ``tolerance``
    of n . x + d = 0, refitted ``rounds`` times (normal: the centred inliers' smallest singular vector).

    RANSAC's plane is the one through its luckiest three points: another sample moves it by a fraction of the
    tolerance, and the masks with it; the fit over all its inliers is the same whichever sample found them."""
    inliers = np.flatnonzero(np.abs(points @ normal + offset) < tolerance)
    for _ in range(rounds):
        if len(inliers) < 3:
            break
        centre = points[inliers].mean(axis=0)
        fitted = np.linalg.svd(points[inliers] - centre, full_matrices=False)[2][-1]
        fitted = fitted if fitted @ normal >= 0 else -fitted
        normal, offset = fitted, float(-fitted @ centre)
        refitted = np.flatnonzero(np.abs(points @ normal + offset) < tolerance)
        if np.array_equal(refitted, inliers):
            break
        inliers = refitted
    return normal, offset, inliers


def _ground_plane(
    points: np.ndarray, rho: np.ndarray, up: np.ndarray, centres: np.ndarray, radius: float, options: TargetRegionOptions
):
    if len(points) < 50:
        return None
    import open3d as o3d

    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
    o3d.utility.random.seed(0)
    plane, _ = cloud.segment_plane(options.ground_tolerance * radius, 3, 1000)
    normal, offset = np.asarray(plane[:3], dtype=float), float(plane[3])
    scale = np.linalg.norm(normal)
    normal, offset, inliers = refine_plane(points, normal / scale, offset / scale, options.ground_tolerance * radius)
    if normal @ up < 0:
        normal, offset = -normal, -offset
    tilt = np.degrees(np.arccos(np.clip(normal @ up, -1.0, 1.0)))
    cameras_above = np.mean(centres @ normal + offset > 0) > 0.9
    spread = np.percentile(rho[inliers], 90) if len(inliers) else 0.0
    others = np.ones(len(points), dtype=bool)
    others[inliers] = False
    others &= rho < options.inner_radius
    heights = points[others] @ normal + offset
    below_all = np.mean(heights > -options.soil_depth * radius) >= 0.9 if others.any() else True
    if (
        tilt > options.max_ground_tilt_deg
        or not cameras_above
        or len(inliers) < options.min_ground_fraction * len(points)
        or spread < options.min_ground_spread
        or not below_all  # the soil surface in the pot: the pot's sides lie below it
    ):
        return None
    return normal, offset


def find_target_region(reconstruction, options: Optional[TargetRegionOptions] = None) -> Optional[TargetRegion]:
    """The region the cameras orbit (see the module docstring), or None when the capture is no orbit of a subject."""
    options = options or TargetRegionOptions()
    images = [image for image in reconstruction.images.values() if image.has_pose]
    if len(images) < 3 or reconstruction.num_points3D() == 0:
        return None
    centres = np.array([image.projection_center() for image in images])
    rotations = np.array([image.cam_from_world().rotation.matrix() for image in images])
    centroid, axis, radius = orbit_frame(centres)
    up = camera_up(rotations)
    axis = axis if axis @ up >= 0 else -axis
    e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    frame = np.stack([e1, np.cross(axis, e1), axis])
    facing_back = -rotations[:, 2, :]  # from what each camera looks at back towards it
    if min(azimuth_span_deg(centres, centroid, frame), azimuth_span_deg(centroid + facing_back, centroid, frame)) < options.min_turn_deg:
        return None
    points = reconstruction.points3D
    xyz = np.array([p.xyz for p in points.values()])
    errors = np.array([p.error for p in points.values()])
    tracks = np.array([p.track.length() for p in points.values()])
    reliable = (tracks >= 3) & (errors <= 3.0 * np.median(errors))
    rho = radial_distance(xyz, centroid, axis, radius)
    near_axis = reliable & (rho < options.ground_search)
    ground = _ground_plane(xyz[near_axis], rho[near_axis], axis, centres, radius, options)
    above = np.ones(len(xyz), dtype=bool)
    if ground is not None:
        normal, offset = ground
        above = xyz @ normal + offset > max(options.ground_clearance, options.min_target_height) * radius
    candidate = reliable & (rho < options.inner_radius) & above
    framed = bool(candidate.sum() < options.min_points)
    if framed:
        if ground is None:
            return None
        low, high = viewed_box(reconstruction, images, centroid, frame, radius, options.inner_radius)
    else:
        local = (xyz[candidate] - centroid) @ frame.T
        low, high = np.percentile(local, [1, 99], axis=0)
        grow = options.box_margin * (high - low)
        low, high = low - grow, high + grow
        across = (xyz - centroid) @ frame[:2].T
        paired = ((tracks >= options.extent_min_track) & (errors <= 3.0 * np.median(errors)) & above
                  & np.all((across >= low[:2]) & (across <= high[:2]), axis=1))
        if paired.sum() >= options.min_points:
            high[2] = max(high[2], float(np.percentile((xyz[paired] - centroid) @ axis, 99)) + grow[2])
    if ground is not None:  # the box stands on the ground: its floor is where the plane crosses the axis
        normal, offset = ground
        low[2] = -(centroid @ normal + offset) / max(normal @ axis, 1e-6)
    return TargetRegion(
        origin=centroid, frame=frame, box_min=low, box_max=high, ground=ground,
        orbit_radius=radius, num_points=int(candidate.sum()), framed=framed,
        clearance=0.5 * options.ground_clearance * radius if ground is not None else 0.0,
        target_height=max(options.ground_clearance, options.min_target_height) * radius if ground is not None else 0.0,
    )


def viewed_box(
    reconstruction, images, origin: np.ndarray, frame: np.ndarray, radius: float, half_width: float
) -> Tuple[np.ndarray, np.ndarray]:
    """(low, high) in the orbit frame of what the views frame round the axis: +-``half_width`` r across, up to
    the height at which the ray through the top centre of each view passes closest to the axis (the highest
    of them); the floor is the caller's (the ground plane).

    Closest approach of the ray o + t d to the axis p(s) = s a (frame coordinates, a = up): with the components
    across the axis o', d', t = -o'.d' / |d'|^2, and the height there is o_z + t d_z."""
    heights = []
    for image in images:
        camera = reconstruction.cameras[image.camera_id]
        ray_cam = np.append(camera.cam_from_img(np.array([[camera.principal_point_x, 0.0]]))[0], 1.0)
        world_from_cam = image.cam_from_world().rotation.matrix().T
        o = (np.asarray(image.projection_center()) - origin) @ frame.T
        d = (world_from_cam @ ray_cam) @ frame.T
        across = d[:2] @ d[:2]
        t = max(-(o[:2] @ d[:2]) / across, 0.0) if across > 1e-12 else 0.0
        heights.append(o[2] + t * d[2])
    extent = half_width * radius
    return np.array([-extent, -extent, -np.inf]), np.array([extent, extent, float(np.max(heights))])
