"""Occluded views: a view whose colours on the target disagree with the other views' is found; exposure is not."""

from __future__ import annotations

import numpy as np

from tomato_nerf.capture.occluded_views import OccludedViewOptions, occluded_views, view_agreement, visible_voxels
from tests.capture.test_capture_hull import SIZE, _ball, _camera_rays, _orbit

CENTRE = np.array([0.0, 0.0, 0.6])
RADIUS = 0.4
SPACING = 0.03


def _texture(points: np.ndarray) -> np.ndarray:
    """Leaf greens in 0.1 m stripes of two shades (RGB in [0, 1]), fixed to the ball's surface."""
    light = (np.floor(points[:, 0] / 0.1) + np.floor(points[:, 2] / 0.1)) % 2 == 0
    return np.where(light[:, None], [0.35, 0.7, 0.25], [0.1, 0.35, 0.1])


def _render(view, occluder: bool = False, exposure: float = 1.0) -> np.ndarray:
    """The textured ball on grey, ray-traced; ``occluder``: a flat leaf of another green 0.5 m before the lens
    covering the image's left half."""
    origin, rays = _camera_rays(view)
    to_centre = CENTRE - origin
    along = rays @ to_centre
    gap = RADIUS**2 - (to_centre @ to_centre - along**2)
    hit = (along > 0) & (gap >= 0)
    t = along - np.sqrt(np.maximum(gap, 0.0))
    image = np.full(SIZE + (3,), 0.55)
    image[hit] = _texture(origin + rays[hit] * t[hit, None])
    if occluder:
        image[:, : SIZE[1] // 2] = [0.55, 0.85, 0.45]
    return np.clip(image * exposure, 0, 1)


def _agreement(occluded_view: int = -1, dark_view: int = -1):
    views = _orbit(16)
    frames = {view.name: _render(view, occluder=k == occluded_view, exposure=0.75 if k == dark_view else 1.0)
              for k, view in enumerate(views)}
    voxels = _ball(CENTRE, RADIUS, SPACING)
    names = [view.name for view in views]
    return view_agreement(voxels, SPACING, {view.name: view for view in views}, names, frames.__getitem__), names


def test_a_view_with_a_leaf_before_the_lens_is_occluded_and_the_others_are_not():
    agreement, names = _agreement(occluded_view=5)
    found = occluded_views(agreement)
    assert list(found) == [names[5]], (found, agreement)
    assert found[names[5]] < 0.6


def test_a_clean_orbit_and_a_darker_exposure_have_no_occluded_view():
    agreement, _ = _agreement(dark_view=3)
    assert min(agreement.values()) > 0.8 * np.median(list(agreement.values())), agreement
    assert occluded_views(agreement) == {}


def test_only_the_near_side_of_the_ball_is_visible():
    view = _orbit(16)[0]
    voxels = _ball(CENTRE, RADIUS, SPACING)
    seen, _, _ = visible_voxels(view, voxels, SIZE, 1.5 * SPACING)
    camera = -view.pose.matrix_3x4[:, :3].T @ view.pose.matrix_3x4[:, 3]
    towards = (voxels[seen] - CENTRE) @ (camera - CENTRE) / np.linalg.norm(camera - CENTRE)
    assert seen.sum() > 50
    assert np.percentile(towards, 5) > 0.0  # the far half of the ball is hidden


def test_off_or_too_few_views_finds_nothing():
    agreement = {"a": 0.2, "b": 0.9, "c": 0.9}
    assert occluded_views(agreement, OccludedViewOptions(min_ratio=0.0)) == {}
    assert occluded_views({"a": 0.1, "b": 0.9}) == {}
    assert list(occluded_views(agreement)) == ["a"]


def test_an_occluded_view_leaves_the_scene_and_too_many_refuse_it(greenhouse_folder, tmp_path):
    import json
    import shutil

    import pycolmap
    import pytest

    from tomato_nerf.capture.blocked_views import BlockedCapture, BlockedViewOptions
    from tomato_nerf.capture.process import _leave_out
    from tests.capture.conftest import greenhouse_run

    _, output, result = greenhouse_run("random", greenhouse_folder)
    assert result.returncode == 0, result.stderr[-2000:]
    scene = tmp_path / "scene"
    shutil.copytree(output, scene)
    model = pycolmap.Reconstruction(str(scene / "colmap" / "sparse" / "0"))
    transforms = json.loads((scene / "transforms.json").read_text())
    registered = sorted(image.name for image in model.images.values() if image.has_pose)
    given = len(registered)
    with pytest.raises(BlockedCapture, match=f"4 of {given} views .*{registered[3]}"):
        _leave_out(scene, {name: 0.7 for name in registered[3:7]}, registered, transforms, model, given,
                   BlockedViewOptions(), scene)
    kept, transforms = _leave_out(scene, {registered[5]: 0.7}, registered, transforms, model, given,
                                  BlockedViewOptions(), scene)
    assert kept == registered[:5] + registered[6:]
    assert registered[5] not in {frame["file_path"].split("/")[-1] for frame in transforms["frames"]}
    assert not (scene / "images" / registered[5]).exists()
    on_disk = pycolmap.Reconstruction(str(scene / "colmap" / "sparse" / "0"))
    dropped = on_disk.find_image_with_name(registered[5])
    assert dropped is None or not dropped.has_pose
    assert on_disk.num_reg_images() == given - 1
