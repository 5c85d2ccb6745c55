"""The mask checks against the SfM keypoints, and the fallback / refusal that use them (no COLMAP here)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from tomato_nerf.capture import mask_writing
from tomato_nerf.capture.mask_checks import KeypointLabels, MaskCheckOptions, MaskVerdict, check_masks, frame_scores
from tomato_nerf.capture.mask_writing import MaskReport, MasksRejected

SIZE = 96


def _disc(centre, radius, size=SIZE):
    rows, cols = np.mgrid[:size, :size]
    return (rows - centre[0]) ** 2 + (cols - centre[1]) ** 2 <= radius**2


def _views(count=6, seed=0, targets=40):
    """Keypoints of ``count`` views: ``targets`` target points on a disc (the plant), 200 background points elsewhere."""
    rng = np.random.default_rng(seed)
    xy, target, plants = {}, {}, {}
    for k in range(count):
        centre = (48 + 4 * np.sin(k), 48 + 4 * np.cos(k))
        plant = _disc(centre, 20)
        angle, radius = rng.uniform(0, 2 * np.pi, targets), 17 * np.sqrt(rng.uniform(0, 1, targets))
        inside = np.stack([centre[1] + radius * np.cos(angle), centre[0] + radius * np.sin(angle)], axis=1)
        outside = rng.uniform(0, SIZE, (600, 2))
        outside = outside[~plant[outside[:, 1].astype(int), outside[:, 0].astype(int)]][:200]
        name = f"v{k}.png"
        xy[name] = np.concatenate([inside, outside])
        target[name] = np.r_[np.ones(len(inside), bool), np.zeros(len(outside), bool)]
        plants[name] = plant
    return KeypointLabels(xy=xy, target=target), plants


def test_true_masks_pass_and_their_numbers_are_right():
    labels, plants = _views()
    verdict = check_masks(labels, plants)
    assert verdict.passed, verdict.summary()
    recall = [frame["recall"] for frame in verdict.per_frame.values()]
    assert min(recall) == 1.0
    assert verdict.summary().startswith("passed")


def test_masks_on_the_floor_fail_on_both_counts():
    labels, plants = _views()
    floor = {name: _disc((85, 20), 10) for name in plants}  # a floor patch in the corner of every view
    verdict = check_masks(labels, floor)
    assert not verdict.passed
    assert {check.name for check in verdict.failures()} == {"target_recall", "background_leak"}
    assert verdict.summary().startswith("FAILED") and "0 %" in verdict.summary()


def test_masks_of_the_pot_alone_fail_the_recall():
    labels, plants = _views()
    pot = {name: mask & (np.arange(SIZE)[:, None] > 58) for name, mask in plants.items()}  # the lowest quarter
    verdict = check_masks(labels, pot)
    assert "target_recall" in {check.name for check in verdict.failures()}
    assert verdict.per_frame and all(frame["recall"] < 0.5 for frame in verdict.per_frame.values())


def test_a_mask_no_better_than_chance_has_leak_one():
    rng = np.random.default_rng(3)
    labels, _ = _views(1)
    name = next(iter(labels.xy))
    noise = np.kron(rng.uniform(size=(SIZE // 8, SIZE // 8)) < 0.5, np.ones((8, 8), bool))  # 8 px blocks at random
    _, leak = frame_scores(noise, labels.xy[name], labels.target[name], MaskCheckOptions())
    assert 0.8 < leak < 1.2
    _, leak_true = frame_scores(_disc((48 + 4 * np.sin(0), 48 + 4 * np.cos(0)), 20), labels.xy[name], labels.target[name],
                                MaskCheckOptions())
    assert leak_true == 0.0


def test_too_few_keypoints_even_pooled_is_undecided_not_passed():
    labels, plants = _views(2, targets=6)  # 12 target keypoints in all: fewer than 3 views x 10
    verdict = check_masks(labels, plants)
    assert not verdict.decided and not verdict.passed
    assert "not checked" in verdict.summary() and "12 SfM keypoints" in verdict.summary()


def test_views_too_sparse_alone_are_judged_pooled():
    """6 target keypoints per view (a plant before a textured floor): no view decides alone, 36 decide together."""
    labels, plants = _views(6, targets=6)
    true = check_masks(labels, plants)
    assert true.decided and true.passed, true.summary()
    assert "pooled over 6 views: 36 keypoints" in true.summary()
    floor = check_masks(labels, {name: _disc((85, 20), 10) for name in plants})
    assert floor.decided and not floor.passed
    assert {check.name for check in floor.failures()} == {"target_recall", "background_leak"}
    pot = check_masks(labels, {name: mask & (np.arange(SIZE)[:, None] > 58) for name, mask in plants.items()})
    assert "target_recall" in {check.name for check in pot.failures()}


def test_too_few_target_keypoints_leave_the_recall_to_the_foliage_check():
    """Looking down at a plant before a textured floor, SfM puts almost no points on the plant (12 here): the floor's
    keypoints still say whether the masks hide it, and the foliage check stands in for the recall."""
    from tomato_nerf.capture.mask_checks import MaskCheck

    labels, plants = _views(6, targets=2)
    foliage_ok = MaskCheck("foliage_recall", 0.99, 0.9, True, "foliage held")
    true = check_masks(labels, plants)
    assert true.awaits_foliage and not true.passed and "12 SfM keypoints" in true.summary()
    true.add_foliage(foliage_ok)
    assert true.decided and true.passed, true.summary()
    assert "foliage check stands in" in true.summary()
    floor = check_masks(labels, {name: _disc((85, 20), 10) for name in plants})
    floor.add_foliage(foliage_ok)
    assert not floor.passed and {check.name for check in floor.failures()} == {"background_leak"}
    leafless = check_masks(labels, plants)
    leafless.add_foliage(MaskCheck("foliage_recall", 0.4, 0.9, False, "foliage missing"))
    assert not leafless.passed and [check.name for check in leafless.failures()] == ["foliage_recall"]


def test_points_just_above_the_floor_are_neither_target_nor_background():
    """Leaf edges matched with the floor behind them triangulate a little above the floor, away from the plant:
    they must not count as the plant's points (the true masks of a downward orbit then missed 39 % of them)."""
    from tomato_nerf.capture.target_region import TargetRegion

    heights = {1: 0.6, 2: 0.9, 3: 0.1, 4: 0.2, 5: 0.0}  # plant, plant, floor band (0.03 r and 0.07 r), floor
    positions = {1: (0.1, 0.0), 2: (0.0, 0.1), 3: (0.4, 0.3), 4: (-0.3, 0.4), 5: (1.5, 0.0)}
    points = {i: SimpleNamespace(xyz=np.array([*positions[i], z]), error=0.5, track=SimpleNamespace(length=lambda: 4))
              for i, z in heights.items()}
    keypoints = [SimpleNamespace(xy=np.array([float(i), 0.0]), has_point3D=lambda: True, point3D_id=i) for i in heights]
    image = SimpleNamespace(name="v0.png", has_pose=True, points2D=keypoints)
    model = SimpleNamespace(points3D=points, images={0: image})
    region = TargetRegion(origin=np.zeros(3), frame=np.eye(3), box_min=np.array([-0.5, -0.5, 0.0]),
                          box_max=np.array([0.5, 0.5, 1.3]), ground=(np.array([0.0, 0.0, 1.0]), 0.0),
                          orbit_radius=3.0, num_points=2, clearance=0.03, target_height=0.3)
    labels = KeypointLabels.from_model(model, region, MaskCheckOptions())
    by_point = dict(zip(labels.xy["v0.png"][:, 0].astype(int), labels.target["v0.png"]))
    assert by_point == {1: True, 2: True, 5: False}  # 3 and 4 are in the floor band: not labelled


def _fake_candidates(methods_and_masks):
    def candidates(scene_dir, names, method, options, reconstruction, region):
        return [(name, (lambda masks=masks: ((lambda frame, image: masks[frame]), ""))) for name, masks in methods_and_masks], False
    return candidates


def _score_against(labels):
    def score(folder, method, maker):
        folder.mkdir(parents=True, exist_ok=True)
        masks = {name: maker(name, None) for name in labels.xy}
        return MaskReport(method=method, verdict=check_masks(labels, masks)), folder
    return score


def test_the_first_method_that_passes_is_kept_and_the_failing_one_named(tmp_path: Path, monkeypatch):
    labels, plants = _views()
    floor = {name: _disc((85, 20), 10) for name in plants}
    monkeypatch.setattr(mask_writing, "mask_candidates", _fake_candidates([("geometry", floor), ("sfm-colour", plants),
                                                                            ("plant", floor)]))
    report = mask_writing._first_good(tmp_path, list(plants), SimpleNamespace(mask_method="geometry"), None, None, _score_against(labels))
    assert report.method == "sfm-colour" and report.passed
    assert report.note == "geometry failed its checks"
    assert (tmp_path / "masks").is_dir() and not list(tmp_path.glob(".masks_*"))


def test_when_every_method_fails_nothing_is_written_and_one_line_says_what_to_do(tmp_path: Path, monkeypatch):
    labels, plants = _views()
    floor = {name: _disc((85, 20), 10) for name in plants}
    monkeypatch.setattr(mask_writing, "mask_candidates", _fake_candidates([("geometry", floor), ("plant", floor)]))
    with pytest.raises(MasksRejected) as raised:
        mask_writing._first_good(tmp_path, list(plants), SimpleNamespace(mask_method="geometry"), None, None, _score_against(labels))
    message = str(raised.value)
    assert "\n" not in message and "geometry: " in message and "; plant: " in message
    assert len(message) < 700, message  # the numbers alone: the sentences are in the log above it
    assert "--masks DIR" in message and "--mask-method none" in message
    assert not (tmp_path / "masks").exists() and not list(tmp_path.glob(".masks_*"))


def test_a_report_without_a_model_says_it_was_not_checked():
    report = MaskReport(method="plant")
    assert report.passed and report.check_row().startswith("not checked")
    assert MaskReport(method="geometry", verdict=MaskVerdict(decided=False, reason="x")).passed is False



def _orbit_views(count=12, size=64, radius=3.0):
    """A ring of pinhole views (pycolmap cameras and poses) round a plant on the z axis, level at z = 0.5."""
    import pycolmap

    camera = pycolmap.Camera(model="PINHOLE", width=size, height=size, params=[50.0, 50.0, size / 2, size / 2])
    images = []
    for k in range(count):
        angle = 2 * np.pi * k / count
        centre = np.array([radius * np.cos(angle), radius * np.sin(angle), 0.5])
        forward = -centre * np.array([1, 1, 0]) / radius
        down = np.array([0.0, 0.0, -1.0])
        right = np.cross(down, forward)
        rotation = np.stack([right, down, forward])  # cam_from_world rows: x right, y down, z forward
        pose = pycolmap.Rigid3d(pycolmap.Rotation3d(rotation), -rotation @ centre)
        images.append(SimpleNamespace(name=f"v{k}.png", has_pose=True, camera=camera, cam_from_world=lambda pose=pose: pose))
    return SimpleNamespace(images={k: image for k, image in enumerate(images)}), images


def _silhouettes(images, points, size=64, close=True):
    """Each view's mask of the projected ``points`` (dense samples of a solid), closed by 3 px (``close``)."""
    import cv2

    from tomato_nerf.capture.sfm_masks import project_to_pixels

    masks = {}
    for image in images:
        rows, cols, visible = project_to_pixels(image, points, (size, size))
        drawn = np.zeros((size, size), np.uint8)
        drawn[rows[visible], cols[visible]] = 1
        masks[image.name] = (cv2.morphologyEx(drawn, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)) if close else drawn) > 0
    return masks


def _cylinder(centre_xy, radius, z0, z1, count=20000, seed=0):
    rng = np.random.default_rng(seed)
    angle, r = rng.uniform(0, 2 * np.pi, count), radius * np.sqrt(rng.uniform(0, 1, count))
    return np.stack([centre_xy[0] + r * np.cos(angle), centre_xy[1] + r * np.sin(angle), rng.uniform(z0, z1, count)], 1)


def test_masks_without_the_leaves_fail_the_foliage_check_whole_masks_pass():
    """The two-loop capture of retired release seed 1002: masks on the pot and the fruit, the untextured leaves
    lost, passed every keypoint check (SfM had no points on those leaves). Here: a pot (z 0-0.3) and a crown of
    leaves (z 0.3-1.2) on the axis, a neighbour's leaves of the same colour 1.5 away (outside the box, in some views
    behind the plant); foliage = the leaves of both."""
    from tomato_nerf.capture.hull_checks import foliage_recall
    from tomato_nerf.capture.target_region import TargetRegion

    model, images = _orbit_views()
    pot, leaves = _cylinder((0, 0), 0.25, 0.0, 0.3), _cylinder((0, 0), 0.4, 0.3, 1.2, seed=1)
    neighbour = _cylinder((1.5, 0.8), 0.4, 0.3, 1.2, seed=2)
    foliage = _silhouettes(images, np.concatenate([leaves, neighbour]))
    whole, pot_only = _silhouettes(images, np.concatenate([pot, leaves])), _silhouettes(images, pot)
    region = TargetRegion(origin=np.zeros(3), frame=np.eye(3), box_min=np.array([-0.5, -0.5, 0.0]),
                          box_max=np.array([0.5, 0.5, 1.3]), ground=(np.array([0.0, 0.0, 1.0]), 0.0),
                          orbit_radius=3.0, num_points=100)
    options = MaskCheckOptions()
    good, why = foliage_recall(model, whole, foliage, region, options)
    bad, _ = foliage_recall(model, pot_only, foliage, region, options)
    assert why == "" and len(good) == len(images)
    assert min(good.values()) > 0.95, good  # the neighbour's leaves are not the target's: carved away
    assert max(bad.values()) < 0.3, bad
    # leaves of plant colour all round (a hedge filling every view): nothing to judge, said so
    everywhere = {name: np.ones_like(mask) for name, mask in foliage.items()}
    scores, why = foliage_recall(model, pot_only, everywhere, region, options)
    assert scores == {} and "lie round the target, not on it" in why


def test_the_box_grows_to_the_targets_foliage_not_to_a_neighbour_beside_it():
    """Leaf tips have no SfM points, so the box from the points stops short of them (two loops, tuning seed 301:
    masks IoU 0.853 / 0.782 with that box, 0.894 / 0.835 with the box grown to the foliage). A neighbour standing
    inside the carving's grid is a part of its own and neither widens the box nor counts as the target's."""
    from tomato_nerf.capture.hull_checks import carve_foliage
    from tomato_nerf.capture.target_region import TargetRegion

    model, images = _orbit_views()
    leaves, neighbour = _cylinder((0, 0), 0.4, 0.3, 1.2, seed=1), _cylinder((0.62, 0.0), 0.03, 0.3, 1.2, seed=2)
    foliage = _silhouettes(images, np.concatenate([leaves, neighbour]), close=False)
    region = TargetRegion(origin=np.zeros(3), frame=np.eye(3), box_min=np.array([-0.3, -0.3, 0.0]),
                          box_max=np.array([0.3, 0.3, 1.3]), ground=(np.array([0.0, 0.0, 1.0]), 0.0),
                          orbit_radius=3.0, num_points=100)
    carved, why = carve_foliage(model, foliage, region, MaskCheckOptions())
    assert why == "" and carved.local[:, 0].max() < 0.5  # the neighbour's voxels (x > 0.59) are not the target's
    wide = region.covering(carved.local)
    assert wide.widened and 0.33 < wide.box_max[0] < 0.5 and -0.5 < wide.box_min[1] < -0.33, (wide.box_min, wide.box_max)
    assert wide.box_min[2] == region.box_min[2] and wide.box_max[2] == region.box_max[2]  # up only, and no higher


def _plant_in_its_box():
    """(model, each view's silhouette of a pot and a column of leaves, the target box round them)."""
    from tomato_nerf.capture.target_region import TargetRegion

    model, images = _orbit_views()
    plant = _silhouettes(images, np.concatenate([_cylinder((0, 0), 0.25, 0.0, 0.3), _cylinder((0, 0), 0.4, 0.3, 1.2, seed=1)]))
    region = TargetRegion(origin=np.zeros(3), frame=np.eye(3), box_min=np.array([-0.5, -0.5, 0.0]),
                          box_max=np.array([0.5, 0.5, 1.3]), ground=(np.array([0.0, 0.0, 1.0]), 0.0),
                          orbit_radius=3.0, num_points=100)
    return model, plant, region


def test_mask_pixels_no_other_view_confirms_are_not_explained_by_the_hull():
    """Colour-index masks hold the neighbours each view sees beside the plant, in a different place in every view:
    the masks' visual hull does not explain them (two loops, tuning seed 303: those masks passed every other check
    at IoU 0.76). Here: each view's mask is the plant's silhouette plus a blob of its own."""
    from tomato_nerf.capture.hull_checks import multiview_consistency

    model, plant, region = _plant_in_its_box()
    rng = np.random.default_rng(0)
    blobs = {name: mask | _disc((rng.integers(8, 20), rng.integers(8, 56)), 7, size=64) for name, mask in plant.items()}
    true = np.array(list(multiview_consistency(model, plant, region).values()))
    spotted = np.array(list(multiview_consistency(model, blobs, region).values()))
    assert true[:, 1].mean() > 0.9 and spotted[:, 1].mean() < 0.8, (true.mean(0), spotted.mean(0))


def test_slivers_too_thin_for_the_voxels_count_as_explained():
    """Leaf edges and petioles a pixel wide fall between the hull's voxels (radius 2.5 m, tuning seed 301: geometry
    masks of IoU 0.87 / 0.78 were 73-76 % explained and refused): 1-px lines of each view's own count as explained
    (a blob of each view's own does not: the test above)."""
    from tomato_nerf.capture.hull_checks import multiview_consistency

    model, plant, region = _plant_in_its_box()
    rng = np.random.default_rng(0)
    lined = {}
    for name, mask in plant.items():
        lined[name] = mask.copy()
        for row in rng.choice(np.arange(4, 60, 3), size=6, replace=False):
            lined[name][row, rng.integers(0, 8) : rng.integers(40, 64)] = True
    added = np.mean([(lined[name] & ~plant[name]).sum() / lined[name].sum() for name in plant])
    explained = np.array(list(multiview_consistency(model, lined, region).values()))[:, 1]
    assert added > 0.3 and explained.mean() > 0.9, (added, explained.mean())


@pytest.mark.parametrize("fraction, method, expected", [
    (0.2, "geometry", ["geometry", "sfm-colour"]),  # before a near background no colour-index fallback
    (0.0, "geometry", ["geometry", "sfm-colour", "plant"]),
    (0.2, "plant", ["plant"]),  # asked for: written (and checked)
])
def test_colour_index_masks_are_a_fallback_only_before_a_far_background(tmp_path: Path, monkeypatch, fraction, method,
                                                                         expected):
    monkeypatch.setattr(mask_writing, "near_background_fraction", lambda reconstruction: fraction)
    candidates, _ = mask_writing.mask_candidates(tmp_path, [], method, SimpleNamespace(), object(), None)
    assert [name for name, _ in candidates] == expected
