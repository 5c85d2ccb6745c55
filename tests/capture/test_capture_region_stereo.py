"""The target region's ray intervals and the two-range stereo, against plain reference computations.

A small ray-cast world: a textured square card (the 'plant') inside the target box in front of a textured
wall far behind it, seen by five pinhole cameras on an arc; the stereo score must be positive on the card's
pixels and negative on the wall's, and the ZNCC cost must equal a loop over windows.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tomato_nerf.capture.region_stereo import RegionStereoOptions, StereoView, _window_cost, region_scores
from tomato_nerf.capture.target_region import TargetRegion, TargetRegionOptions, _ground_plane, azimuth_span_deg, refine_plane

SIZE, FOCAL = 64, 70.0


def _box(ground=None, clearance: float = 0.0) -> TargetRegion:
    return TargetRegion(
        origin=np.zeros(3), frame=np.eye(3), box_min=np.array([-0.3, -0.3, 0.0]), box_max=np.array([0.3, 0.3, 0.8]),
        ground=ground, orbit_radius=2.0, num_points=100, clearance=clearance,
    )


@pytest.mark.parametrize("clearance", [0.0, 0.05])
def test_ray_interval_matches_sampling_along_the_rays(clearance: float):
    rng = np.random.default_rng(0)
    region = _box(ground=(np.array([0.0, 0.0, 1.0]), -0.2), clearance=clearance)  # floor at z = 0.2 cuts the box
    origins = rng.uniform([-2, -2, 0.25], [2, 2, 3.0], (400, 3))  # cameras stand above the ground
    directions = rng.normal(size=(400, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    t_near, t_far = region.ray_interval(origins, directions)
    t = np.linspace(0, 6, 6001)
    points = origins[:, None] + t[None, :, None] * directions[:, None]
    inside = np.all((points >= region.box_min) & (points <= region.box_max), axis=-1)
    in_front_of_ground = np.cumprod(points[..., 2] >= 0.2 + clearance, axis=1).astype(bool)  # the ground occludes
    reference = inside & in_front_of_ground
    for k in range(len(origins)):
        hit = reference[k]
        if hit.sum() < 3:
            assert t_far[k] - t_near[k] < 0.01
            continue
        assert t_far[k] > t_near[k]
        assert abs(t[hit].min() - t_near[k]) < 2e-3 and abs(t[hit].max() - t_far[k]) < 2e-3


def test_azimuth_span_of_an_orbit_and_of_a_forward_facing_arc():
    angles = np.radians(np.arange(0, 360, 10))
    orbit = np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)], 1)
    assert azimuth_span_deg(orbit, np.zeros(3), np.eye(3)) == pytest.approx(350.0)
    arc = orbit[:4]  # 0-30 deg
    assert azimuth_span_deg(arc, np.zeros(3), np.eye(3)) == pytest.approx(30.0)


def test_ground_plane_is_the_floor_not_the_soil_in_the_pot():
    rng = np.random.default_rng(1)
    centres = np.stack([2 * np.cos(np.linspace(0, 6, 30)), 2 * np.sin(np.linspace(0, 6, 30)), np.full(30, 1.2)], 1)
    floor = np.c_[rng.uniform(-3, 3, (600, 2)), np.zeros(600)]
    plant = rng.normal(0, 0.15, (300, 3)) + np.array([0, 0, 0.6])
    soil = np.c_[rng.uniform(-0.15, 0.15, (400, 2)), np.full(400, 0.3)]
    up = np.array([0.0, 0.0, 1.0])
    options = TargetRegionOptions()
    with_floor = np.concatenate([floor, plant, soil])
    rho = np.linalg.norm(with_floor[:, :2], axis=1) / 2.0
    normal, offset = _ground_plane(with_floor, rho, up, centres, 2.0, options)
    assert normal @ up > 0.99 and abs(offset) < 0.03
    no_floor = np.concatenate([plant, soil])
    assert _ground_plane(no_floor, np.linalg.norm(no_floor[:, :2], axis=1) / 2.0, up, centres, 2.0, options) is None


def test_a_noisy_floor_round_the_pot_is_still_the_ground():
    """Looking down, much of the floor SfM triangulates lies near the pot with noise of a few RANSAC tolerances:
    the floor points just under the plane are noise, not the pot's sides below a soil surface."""
    rng = np.random.default_rng(2)
    centres = np.stack([2 * np.cos(np.linspace(0, 6, 30)), 2 * np.sin(np.linspace(0, 6, 30)), np.full(30, 1.6)], 1)
    floor = np.c_[rng.uniform(-3, 3, (600, 2)), np.zeros(600)]
    near_pot = np.c_[rng.uniform(-1.0, 1.0, (300, 2)), -np.abs(rng.normal(0, 0.03, 300))]  # 1-3 tolerances below
    plant = rng.normal(0, 0.15, (150, 3)) + np.array([0, 0, 0.6])
    points = np.concatenate([floor, near_pot, plant])
    rho = np.linalg.norm(points[:, :2], axis=1) / 2.0
    up = np.array([0.0, 0.0, 1.0])
    found = _ground_plane(points, rho, up, centres, 2.0, TargetRegionOptions())
    assert found is not None and found[0] @ up > 0.99 and abs(found[1]) < 0.03
    strict = TargetRegionOptions(soil_depth=TargetRegionOptions().ground_tolerance)  # the old rule: one tolerance down
    assert _ground_plane(points, rho, up, centres, 2.0, strict) is None


def test_refined_ground_plane_does_not_depend_on_the_ransac_sample():
    """Two RANSAC planes a fraction of the tolerance apart (two samples of one floor) refit to one plane: the
    least-squares plane of the points within the tolerance (np.polyfit of z on x, y as the reference)."""
    rng = np.random.default_rng(3)
    floor = np.c_[rng.uniform(-3, 3, (800, 2)), rng.normal(0, 0.004, 800)]
    clutter = rng.uniform([-3, -3, 0.05], [3, 3, 1.5], (300, 3))
    points = np.concatenate([floor, clutter])
    fits = []
    for tilt, lift in [(0.0, 0.0), (0.003, 0.004), (-0.002, -0.005)]:
        normal = np.array([tilt, 0.0, 1.0]) / np.hypot(tilt, 1.0)
        fits.append(refine_plane(points, normal, lift, tolerance=0.02))
    for normal, offset, inliers in fits[1:]:
        assert np.allclose(normal, fits[0][0], atol=1e-12) and offset == pytest.approx(fits[0][1], abs=1e-12)
        assert np.array_equal(inliers, fits[0][2])
    normal, offset, inliers = fits[0]
    slope_x, slope_y, height = np.linalg.lstsq(np.c_[points[inliers, :2], np.ones(len(inliers))], points[inliers, 2], rcond=None)[0]
    reference = np.array([-slope_x, -slope_y, 1.0]) / np.linalg.norm([slope_x, slope_y, 1.0])
    assert normal @ reference > 1 - 1e-6 and abs(offset + height * reference[2]) < 1e-3
    assert len(inliers) >= 780 and inliers.max() < 800 + 300


def test_window_cost_is_one_minus_zncc_of_each_window():
    rng = np.random.default_rng(2)
    reference = torch.from_numpy(rng.uniform(0, 1, (12, 12)).astype(np.float32))
    warped = torch.from_numpy(rng.uniform(0, 1, (2, 12, 12)).astype(np.float32))
    warped[1] = 0.5 * reference + 0.2  # a gain and an offset: ZNCC 1, cost 0
    warped[0, 0, 0] = float("nan")  # a source pixel off its frame
    cost = _window_cost(reference, warped, 3).numpy()
    assert np.allclose(cost[1, 1:-1, 1:-1], 0.0, atol=1e-4)
    for i, j in [(5, 5), (2, 9), (10, 3)]:
        a = reference[i - 1 : i + 2, j - 1 : j + 2].numpy().ravel()
        b = warped[0, i - 1 : i + 2, j - 1 : j + 2].numpy().ravel()
        zncc = np.mean((a - a.mean()) * (b - b.mean())) / (a.std() * b.std())
        assert cost[0, i, j] == pytest.approx(1 - zncc, abs=1e-4)
    assert np.isnan(cost[0, 1, 1]) and not np.isnan(cost[0, 3, 3])  # windows touching the missing pixel


def _texture(u: np.ndarray, v: np.ndarray, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out = np.zeros_like(u)
    for _ in range(12):
        k = rng.uniform(4, 25, 2)
        out += np.sin(k[0] * u + rng.uniform(0, 6)) * np.sin(k[1] * v + rng.uniform(0, 6))
    return 0.5 + 0.08 * out


def _render(camera_from_world: np.ndarray, centre: np.ndarray) -> tuple:
    """Grey image and 'card' mask: a card x in [-0.2, 0.2], z in [0.2, 0.6] at y = 0; a wall at y = 6."""
    jj, ii = np.meshgrid(np.arange(SIZE) + 0.5, np.arange(SIZE) + 0.5)
    rays = np.stack([(jj - SIZE / 2) / FOCAL, (ii - SIZE / 2) / FOCAL, np.ones_like(jj)], -1) @ camera_from_world[:3, :3]
    t_card = (0.0 - centre[1]) / rays[..., 1]
    hit = centre + t_card[..., None] * rays
    card = (t_card > 0) & (np.abs(hit[..., 0]) < 0.2) & (hit[..., 2] > 0.2) & (hit[..., 2] < 0.6)
    t_wall = (6.0 - centre[1]) / rays[..., 1]
    wall = centre + t_wall[..., None] * rays
    image = np.where(card, _texture(hit[..., 0], hit[..., 2], 1), _texture(wall[..., 0] / 3, wall[..., 2] / 3, 2))
    return image.astype(np.float32), card


def test_stereo_puts_the_card_inside_the_region_and_the_wall_behind_it():
    import pycolmap

    views, masks = [], []
    for azimuth in np.radians([-16, -8, 0, 8, 16]):
        centre = np.array([2.0 * np.sin(azimuth), -2.0 * np.cos(azimuth), 0.4])
        forward = np.array([0.0, 0.0, 0.4]) - centre
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        rotation = np.stack([right, np.cross(forward, right), forward])  # OpenCV: x right, y down, z forward
        image, card = _render(np.c_[rotation.T, np.zeros(3)].T, centre)
        camera = pycolmap.Camera(model="SIMPLE_PINHOLE", width=SIZE, height=SIZE, params=[FOCAL, SIZE / 2, SIZE / 2])
        views.append(StereoView(f"{len(views)}", torch.from_numpy(image), camera, rotation, -rotation @ centre, 1.0))
        masks.append(card)
    score, hits = region_scores(views, _box(), 2, RegionStereoOptions(size=SIZE, sources=4, window=5))
    card = masks[2]
    inner = card & np.roll(card, 3, 0) & np.roll(card, -3, 0) & np.roll(card, 3, 1) & np.roll(card, -3, 1)
    wall = hits & ~card
    wall &= ~np.roll(card, 3, 0) & ~np.roll(card, -3, 0) & ~np.roll(card, 3, 1) & ~np.roll(card, -3, 1)
    assert np.all(hits[card])
    assert np.nanmean(score[inner] > 0) > 0.9, np.nanmean(score[inner] > 0)
    assert np.nanmean(score[wall] < 0) > 0.9, np.nanmean(score[wall] < 0)


def test_parts_stereo_puts_behind_are_dropped_but_never_the_plant():
    from tomato_nerf.capture.geometry_masks import drop_components_behind

    mask = np.zeros((20, 40), dtype=bool)
    mask[2:18, 2:12] = True  # the plant, its mean score pulled down by floor pixels joined to it
    mask[2:8, 25:30] = True  # a neighbour's pot beside it: stereo puts it behind
    mask[12:18, 25:30] = True  # a leaf tip stereo is unsure of but not against
    score = np.zeros((20, 40))
    score[2:6, 2:12] = 0.6
    score[6:18, 2:12] = -0.3
    score[2:8, 25:30] = -0.4
    score[12:18, 25:30] = 0.1
    kept = drop_components_behind(mask, score, threshold=0.05, sure=0.3)
    assert kept[2:18, 2:12].all()  # mean -0.08, but it holds every sure pixel
    assert not kept[2:8, 25:30].any()
    assert kept[12:18, 25:30].all()


class _Rotation:
    def __init__(self, matrix):
        self._matrix = matrix

    def matrix(self):
        return self._matrix


class _Image:
    """What find_target_region reads of a pycolmap image: centre and cam_from_world rotation (rows: camera axes)."""

    def __init__(self, centre, forward):
        forward = forward / np.linalg.norm(forward)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        self.has_pose, self._centre = True, centre
        self._rotation = np.stack([right, np.cross(forward, right), forward])

    def projection_center(self):
        return self._centre

    def cam_from_world(self):
        return type("Pose", (), {"rotation": _Rotation(self._rotation)})()


class _Point:
    def __init__(self, xyz, views=4):
        self.xyz, self.error = xyz, 0.5
        self.track = type("Track", (), {"length": lambda self: views})()


class _Model:
    def __init__(self, images, points, views=None):
        self.images = dict(enumerate(images))
        views = [4] * len(points) if views is None else views
        self.points3D = {k: _Point(p, v) for k, (p, v) in enumerate(zip(points, views))}

    def num_points3D(self):
        return len(self.points3D)


def _downward_orbit(points: np.ndarray) -> "_Model":
    """24 views on a 2 m ring at 1.5 m, looking down at (0, 0, 0.5), with these SfM points."""
    angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.stack([2 * np.cos(angles), 2 * np.sin(angles), np.full(24, 1.5)], axis=1)
    orbit = []
    for centre in ring:
        image = _Image(centre, np.array([0.0, 0.0, 0.5]) - centre)
        image.camera_id = 0
        orbit.append(image)
    model = _Model(orbit, points)
    model.cameras = {0: _Camera()}
    return model


def test_an_orbit_has_a_target_region_a_forward_facing_capture_none():
    """Cameras of a forward-facing capture stand round their own centroid (so their positions span every azimuth)
    but all look one way: no orbit, no target region, whatever the points."""
    from tomato_nerf.capture.target_region import find_target_region

    rng = np.random.default_rng(0)
    plant = rng.normal(0, 0.15, (200, 3)) + np.array([0.0, 0.0, 0.6])
    angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.stack([2 * np.cos(angles), 2 * np.sin(angles), np.full(24, 0.8)], axis=1)
    orbit = [_Image(c, np.array([0.0, 0.0, 0.6]) - c) for c in ring]
    assert find_target_region(_Model(orbit, plant)) is not None
    facing = [_Image(np.array([0.0, -3.0, 0.6]) + 0.3 * (c - ring.mean(0)) / 2, np.array([0.0, 1.0, 0.0])) for c in ring]
    assert find_target_region(_Model(facing, plant)) is None


class _Camera:
    """A pinhole camera as pycolmap's: principal point and pixel -> normalised image coordinates."""

    camera_id, principal_point_x, principal_point_y, focal = 0, 50.0, 50.0, 100.0

    def cam_from_img(self, pixels):
        return (np.asarray(pixels, dtype=float) - [self.principal_point_x, self.principal_point_y]) / self.focal


def test_few_points_above_a_floor_give_the_box_the_views_frame():
    """Looking down at a plant before a textured floor, SfM's points land on the floor: the box is then what the
    views frame round the axis, floor to where the views' top edges cross it (here: the top edge is level with
    the cameras, 1.5 m, half the 53-degree field of view above the 26.6-degree pitch)."""
    from tomato_nerf.capture.target_region import TargetRegionOptions, find_target_region

    rng = np.random.default_rng(1)
    floor = np.c_[rng.uniform(-3, 3, (3000, 2)), np.zeros(3000)]
    sparse_plant = rng.normal(0, 0.1, (10, 3)) + [0.0, 0.0, 0.5]
    model = _downward_orbit(np.concatenate([floor, sparse_plant]))
    orbit = list(model.images.values())
    region = find_target_region(model)
    assert region is not None and region.framed and region.record()["box_from"] == "views"
    corners = region.origin + np.array([region.box_min, region.box_max]) @ region.frame
    assert corners[0, 2] == pytest.approx(0.0, abs=0.02) and corners[1, 2] == pytest.approx(1.5, abs=0.02)
    half_width = TargetRegionOptions().inner_radius * 2.0
    assert np.allclose(np.abs(region.box_max[:2]), half_width, rtol=0.02)

    dense = _Model(orbit, np.concatenate([floor, rng.normal(0, 0.1, (300, 3)) + [0.0, 0.0, 0.5]]))
    from_points = find_target_region(dense)
    assert not from_points.framed and (from_points.box_max - from_points.box_min)[0] < half_width
    no_floor = _Model(orbit, sparse_plant)
    no_floor.cameras = model.cameras
    assert find_target_region(no_floor) is None


def test_the_box_reaches_the_upper_leaves_seen_in_pairs_of_views():
    """Two loops at two heights (tuning seed 303): the pot's points are seen by many views, the thin upper leaves'
    by two, and a box from the points of >= 3 views stopped at half the plant's height. Its top now covers the
    points of 2 views above its footprint; their spread across does not widen it."""
    from tomato_nerf.capture.target_region import TargetRegionOptions, find_target_region

    rng = np.random.default_rng(2)
    floor = np.c_[rng.uniform(-3, 3, (1500, 2)), np.zeros(1500)]
    pot = np.c_[rng.normal(0, 0.08, (300, 2)), rng.uniform(0.05, 0.3, 300)]
    leaves = np.c_[rng.normal(0, 0.15, (120, 2)), rng.uniform(0.3, 1.0, 120)]
    noise = np.c_[rng.uniform(-1.0, 1.0, (40, 2)), rng.uniform(0.05, 0.2, 40)]  # two-view mismatches near the floor
    angles = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.stack([2 * np.cos(angles), 2 * np.sin(angles), np.full(24, 0.6)], axis=1)
    orbit = [_Image(c, np.array([0.0, 0.0, 0.5]) - c) for c in ring]
    model = _Model(orbit, np.concatenate([floor, pot, leaves, noise]), [4] * 1800 + [2] * 160)
    height = lambda region: (region.origin + region.box_max @ region.frame)[2]  # noqa: E731
    short = find_target_region(model, TargetRegionOptions(extent_min_track=3))
    tall = find_target_region(model)
    assert height(short) < 0.5 and height(tall) > 0.95, (height(short), height(tall))  # the leaves reach 1.0
    assert np.allclose(tall.box_max[:2], short.box_max[:2]) and np.allclose(tall.box_min[:2], short.box_min[:2])


def test_points_in_the_floor_band_do_not_make_the_box():
    """Looking down 30 degrees (tuning seed 303), SfM matched leaf edges with the floor behind them: points a few
    hundredths of r above the floor, spread over the orbit's middle. Taken as the target, they set a box as wide as
    the orbit and short of the plant's top (masks IoU 0.73); they are not the target, and the box is the views'."""
    from tomato_nerf.capture.target_region import TargetRegionOptions, find_target_region

    rng = np.random.default_rng(3)
    floor = np.c_[rng.uniform(-3, 3, (3000, 2)), np.zeros(3000)]
    band = np.c_[rng.uniform(-1.0, 1.0, (60, 2)), rng.uniform(0.05, 0.18, 60)]  # 0.025-0.09 r above the floor
    sparse_plant = rng.normal(0, 0.1, (10, 3)) + [0.0, 0.0, 0.8]
    model = _downward_orbit(np.concatenate([floor, band, sparse_plant]))
    region = find_target_region(model)
    assert region.framed and region.num_points == 10
    assert region.target_height == pytest.approx(0.1 * region.orbit_radius)
    old_rule = find_target_region(model, TargetRegionOptions(min_target_height=0.02))
    assert not old_rule.framed  # the band's points made the box before
