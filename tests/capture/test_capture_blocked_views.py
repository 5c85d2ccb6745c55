"""Views that something close to the camera fills (`blocked_views`): dropped when few, the capture refused when many."""

from __future__ import annotations

import json
from types import SimpleNamespace

import pytest

from tomato_nerf.capture.blocked_views import BlockedCapture, blocked_views, drop_views, views_to_drop
from tests.capture.conftest import greenhouse_run


def _model(counts: dict) -> SimpleNamespace:
    images = {k: SimpleNamespace(name=name, num_points3D=n, has_pose=True) for k, (name, n) in enumerate(counts.items())}
    return SimpleNamespace(images=images)


def test_a_view_seeing_a_fraction_of_the_usual_points_is_blocked_and_dropped():
    counts = {f"frame_{k:05d}.png": 300 + 5 * (k % 7) for k in range(24)}
    counts["frame_00009.png"] = 40  # a neighbour's leaves fill it
    counts["frame_00010.png"] = 110  # 0.35 of the median: the lower loop of a two-loop capture sees as few
    dropped = views_to_drop(_model(counts), given=len(counts))
    assert list(dropped) == ["frame_00009.png"]
    assert dropped["frame_00009.png"] == pytest.approx(40 / 315, abs=0.01)


def test_many_blocked_views_refuse_the_capture_naming_them():
    counts = {f"frame_{k:05d}.png": 300 for k in range(20)}
    for k in (3, 4):
        counts[f"frame_{k:05d}.png"] = 30
    assert list(views_to_drop(_model(counts), given=20)) == ["frame_00003.png", "frame_00004.png"]  # 18 of 20 kept
    with pytest.raises(BlockedCapture) as refused:  # one more frame given that SfM did not register: 18 of 21
        views_to_drop(_model(counts), given=21)
    message = str(refused.value)
    assert "frame_00003.png, frame_00004.png" in message and "2 of 21" in message and "18 of the 21 frames" in message
    assert "\n" not in message


def test_a_clean_capture_drops_nothing_and_a_dropped_view_leaves_the_model(greenhouse_folder):
    import pycolmap

    _, output, result = greenhouse_run("random", greenhouse_folder)
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads((output / "process_data.json").read_text())["summary"]
    assert summary["frames_dropped_blocked"] == {} and summary["frames_dropped_occluded"] == {}
    model = pycolmap.Reconstruction(str(output / "colmap" / "sparse" / "0"))
    assert blocked_views(model) == {}
    name = sorted(image.name for image in model.images.values() if image.has_pose)[3]
    before = model.num_reg_images()
    drop_views(model, [name])
    assert model.num_reg_images() == before - 1
    assert not model.find_image_with_name(name).has_pose
