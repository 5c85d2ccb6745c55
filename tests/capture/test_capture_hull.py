"""The geometry masks' hull (`TargetHull`): what every view puts in the box stays, what one view adds is carved."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tomato_nerf.capture.geometry_masks import GeometryMaskOptions, TargetHull
from tomato_nerf.capture.target_region import TargetRegion

SIZE = (96, 128)  # rows, cols
FOCAL = 110.0


@dataclass
class _Pose:
    matrix_3x4: np.ndarray

    def matrix(self) -> np.ndarray:
        return self.matrix_3x4


class _Pinhole:
    def img_from_cam(self, points: np.ndarray) -> np.ndarray:
        return FOCAL * points[:, :2] / points[:, 2:3] + np.array([SIZE[1] / 2, SIZE[0] / 2])


@dataclass
class _View:
    """The two things `project_to_pixels` reads of a pycolmap image."""

    name: str
    pose: _Pose
    camera: _Pinhole

    def cam_from_world(self) -> _Pose:
        return self.pose


def _orbit(count: int = 16, radius: float = 3.0) -> list:
    views = []
    for k, angle in enumerate(np.linspace(0, 2 * np.pi, count, endpoint=False)):
        centre = np.array([radius * np.cos(angle), radius * np.sin(angle), 0.6])
        forward = -centre / np.linalg.norm(centre)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        rotation = np.stack([right, down, forward])  # rows: camera x, y, z in the world
        views.append(_View(f"view_{k:02d}.png", _Pose(np.concatenate([rotation, (-rotation @ centre)[:, None]], 1)), _Pinhole()))
    return views


def _camera_rays(view: _View) -> tuple:
    """(camera centre, unit world direction of every pixel's ray)."""
    rows, cols = np.mgrid[: SIZE[0], : SIZE[1]]
    rays_cam = np.stack([(cols + 0.5 - SIZE[1] / 2) / FOCAL, (rows + 0.5 - SIZE[0] / 2) / FOCAL, np.ones(SIZE)], -1)
    rotation, translation = view.pose.matrix_3x4[:, :3], view.pose.matrix_3x4[:, 3]
    rays = rays_cam @ rotation
    return -rotation.T @ translation, rays / np.linalg.norm(rays, axis=-1, keepdims=True)


def _sphere_mask(view: _View, centre: np.ndarray, radius: float) -> np.ndarray:
    """Pixels whose ray meets the sphere (exact silhouette)."""
    origin, rays = _camera_rays(view)
    to_centre = centre - origin
    along = rays @ to_centre
    return (along > 0) & (np.linalg.norm(to_centre) ** 2 - along**2 <= radius**2)


def test_the_hull_keeps_the_object_every_view_sees_and_carves_each_views_own_blobs():
    region = TargetRegion(origin=np.zeros(3), frame=np.eye(3), box_min=np.array([-0.6, -0.6, 0.0]),
                          box_max=np.array([0.6, 0.6, 1.2]), ground=None, orbit_radius=3.0, num_points=100)
    target = np.array([0.0, 0.0, 0.6])
    views = _orbit()
    generator = np.random.default_rng(3)
    masks, truths, blobs = [], [], []
    for view in views:
        truth = _sphere_mask(view, target, 0.3)
        # each view also labels a patch of 'floor' or 'neighbour' behind the box as plant, a different one each time
        row, col = generator.integers(10, SIZE[0] - 10), generator.integers(10, SIZE[1] - 10)
        rows, cols = np.mgrid[: SIZE[0], : SIZE[1]]
        blob = ((rows - row) ** 2 + (cols - col) ** 2 <= 64) & ~truth
        truths.append(truth)
        blobs.append(blob)
        masks.append(truth | blob)
    hull = TargetHull.carve(region, views, iter(masks), GeometryMaskOptions(hull_resolution=48, hull_dilation=1))
    kept_target, kept_blob = [], []
    for view, truth, blob in zip(views, truths, blobs):
        silhouette = hull.silhouette(view.name, SIZE)
        kept_target.append(silhouette[truth].mean())
        if blob.sum() > 20:
            kept_blob.append(silhouette[blob].mean())
    assert min(kept_target) >= 0.97  # the target is never carved
    assert np.mean(kept_blob) <= 0.25  # what one view alone puts there is (blobs overlapping the target stay)
    # with every view's blob in the agreement the answer stays the same: agreement 0.8 tolerates few mistakes
    loose = TargetHull.carve(region, views, iter(masks), GeometryMaskOptions(hull_resolution=48, hull_agreement=0.05))
    assert np.mean([loose.silhouette(v.name, SIZE)[b].mean() for v, b in zip(views, blobs) if b.sum() > 20]) > np.mean(kept_blob)


def test_a_mask_set_holding_what_lies_behind_the_plant_in_every_view_spills_out_of_its_region():
    """Masks of the sphere alone carve a hull inside the target box; masks that also hold the lower half of
    every frame (the floor behind, in every view: consistent, yet not the plant) keep empty space outside it."""
    from types import SimpleNamespace

    from tomato_nerf.capture.hull_checks import hull_spill

    region = TargetRegion(origin=np.zeros(3), frame=np.eye(3), box_min=np.array([-0.6, -0.6, 0.0]),
                          box_max=np.array([0.6, 0.6, 1.2]), ground=None, orbit_radius=3.0, num_points=100)
    views = _orbit()
    for view in views:
        view.has_pose = True
    model = SimpleNamespace(images={k: view for k, view in enumerate(views)})
    sphere = {view.name: _sphere_mask(view, np.array([0.0, 0.0, 0.6]), 0.3) for view in views}
    lower_half = {name: mask | (np.arange(SIZE[0])[:, None] > SIZE[0] // 2) for name, mask in sphere.items()}
    assert hull_spill(model, sphere, region, resolution=40) < 0.05
    assert hull_spill(model, lower_half, region, resolution=40) > 0.5
    # the floor plane z = 0 hides what lies under it: the sphere's cones below the floor do not count
    floored = TargetRegion(**{**region.__dict__, "ground": (np.array([0.0, 0.0, 1.0]), 0.0)})
    assert hull_spill(model, sphere, floored, resolution=40) <= hull_spill(model, sphere, region, resolution=40)


def _ball(centre, radius: float, spacing: float = 0.03) -> np.ndarray:
    axis = np.arange(-radius, radius + 1e-9, spacing)
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    return (grid[np.linalg.norm(grid, axis=1) <= radius] + centre).astype(np.float32)


def test_a_neighbour_in_front_hides_the_target_and_one_behind_it_does_not():
    """The silhouette is the target as each view sees it: where a neighbour's voxels stand between the camera and
    the target, the target is hidden (the truth masks hold only the visible plant)."""
    views = _orbit()
    target, neighbour = np.array([0.0, 0.0, 0.6]), np.array([1.5, 0.0, 0.6])  # on the line to view 0 (x = 3)
    hull = TargetHull(voxels=_ball(target, 0.3), images={v.name: v for v in views}, dilation=1,
                      others=_ball(neighbour, 0.09), cell=0.03)
    front, back = views[0], views[8]  # view 8 stands at x = -3: the neighbour is behind the target
    target_in_front, occluder = _sphere_mask(front, target, 0.3), _sphere_mask(front, neighbour, 0.09)
    seen = hull.silhouette(front.name, SIZE)
    assert seen[target_in_front & occluder].mean() <= 0.05
    assert seen[target_in_front & ~occluder].mean() >= 0.8
    assert hull.silhouette(back.name, SIZE)[_sphere_mask(back, target, 0.3)].mean() >= 0.97
