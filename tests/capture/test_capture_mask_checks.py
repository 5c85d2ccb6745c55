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
    assert "\n" not in message and "geometry masks FAILED" in message and "plant masks FAILED" in message
    assert "--masks DIR" in message and "--mask-method none" in message
    assert not (tmp_path / "masks").exists() and not list(tmp_path.glob(".masks_*"))


def test_a_report_without_a_model_says_it_was_not_checked():
    report = MaskReport(method="plant")
    assert report.passed and report.check_row().startswith("not checked")
    assert MaskReport(method="geometry", verdict=MaskVerdict(decided=False, reason="x")).passed is False
