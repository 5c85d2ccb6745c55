"""tomato_nerf.metrics.capture_scoring: pose errors after a similarity alignment, view-ok counting, mask IoU,
and the scoring of a process-data folder against its synth scene (no SfM: the folder is written by hand)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation

from tomato_nerf.metrics.capture_scoring import aligned_pose_errors, mask_iou, score, score_processed_scene, view_name
from tomato_nerf.synth.cameras import look_at

RADIUS = 1.3


def _orbit(n: int = 12) -> np.ndarray:
    """n OpenGL camera-to-world poses on a circle of radius RADIUS at 0.4 m, looking at (0, 0, 0.3)."""
    poses = []
    for k in range(n):
        az = 2 * np.pi * k / n
        poses.append(look_at(np.array([RADIUS * np.cos(az), RADIUS * np.sin(az), 0.4 + 0.05 * np.sin(3 * az)]), np.array([0, 0, 0.3])))
    return np.stack(poses)


def _similar(poses: np.ndarray, scale: float, rotation: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """The same rig in another world frame: x -> scale R x + offset (camera rotations R @ R_c)."""
    out = poses.copy()
    out[:, :3, :3] = rotation @ poses[:, :3, :3]
    out[:, :3, 3] = (scale * poses[:, :3, 3]) @ rotation.T + offset
    return out


ROTATION = Rotation.from_euler("xyz", [30, -50, 110], degrees=True).as_matrix()


def test_a_similar_rig_has_zero_error():
    """Catches an alignment that does not undo scale / rotation / offset (or compares rotations in the wrong order)."""
    truth = _orbit()
    estimated = _similar(truth, 0.37, ROTATION, np.array([4.0, -2.0, 7.5]))
    rotation_deg, position = aligned_pose_errors(estimated, truth)
    assert rotation_deg.max() < 1e-5 and position.max() < 1e-9
    result = score(estimated, truth, total=len(truth), radius=RADIUS)
    assert result["fraction_ok"] == 1.0 and result["registered"] == len(truth)


def test_a_perturbed_view_and_missing_views_are_failures():
    """Catches a score that ignores a 2-degree error on one view, a 3 % shift of another, or forgets unregistered views."""
    truth = _orbit()
    estimated = _similar(truth, 2.0, ROTATION, np.array([1.0, 2.0, 3.0]))
    estimated[3, :3, :3] = estimated[3, :3, :3] @ Rotation.from_euler("y", 2.0, degrees=True).as_matrix()
    rotation_deg, _ = aligned_pose_errors(estimated, truth)
    assert rotation_deg[3] == pytest.approx(2.0, abs=1e-6) and np.delete(rotation_deg, 3).max() < 1e-5
    estimated[7, :3, 3] += 2.0 * 0.03 * RADIUS * np.array([0.0, 0.0, 1.0])  # 3 % of the radius (world scale 2)
    result = score(estimated, truth, total=len(truth), radius=RADIUS)
    assert result["fraction_ok"] == pytest.approx((len(truth) - 2) / len(truth))
    assert result["position_rel_max"] == pytest.approx(0.03, rel=0.2)
    keep = [k for k in range(len(truth)) if k not in (3, 7)][:8]  # 8 of 12 registered, all good
    assert score(estimated[keep], truth[keep], total=len(truth), radius=RADIUS)["fraction_ok"] == pytest.approx(8 / 12)
    assert score(estimated[:2], truth[:2], total=len(truth), radius=RADIUS)["fraction_ok"] == 0.0


def test_mask_iou_of_known_masks():
    a = np.zeros((4, 6), bool)
    b = np.zeros((4, 6), bool)
    a[:, :3] = True  # 12 pixels
    b[:2, 1:5] = True  # 8 pixels, 4 shared
    assert mask_iou(a, b) == pytest.approx(4 / 16)
    assert mask_iou(a, a) == 1.0 and mask_iou(a, ~a) == 0.0
    assert mask_iou(np.zeros(3, bool), np.zeros(3, bool)) == 1.0


def _write(path: Path, mask: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.where(mask, 255, 0).astype(np.uint8), mode="L").save(path)


@pytest.mark.parametrize("kind", ["images", "video"])
def test_a_processed_folder_is_scored_view_by_view(tmp_path: Path, kind: str):
    """Catches frames matched to the wrong views (video frame k is view k; process-data names frames from 1),
    masks compared with the wrong truth, and unregistered views not counted."""
    truth = _orbit(10)
    scene, output = tmp_path / "scene", tmp_path / "output"
    true_masks = {}
    frames = []
    for k in range(10):
        name = f"frame_{k:05d}.png"
        mask = np.zeros((8, 8), bool)
        mask[: k % 4 + 2, 2:6] = True  # a different mask per view
        true_masks[name] = mask
        _write(scene / "masks" / name, mask)
        frames.append({"file_path": f"images/{name}", "transform_matrix": truth[k].tolist()})
    (scene / "transforms.json").write_text(json.dumps({"frames": frames}))
    (scene / "scene.json").write_text(json.dumps({"views": 10, "orbit_radius": RADIUS}))
    used = [0, 2, 4, 6, 8] if kind == "video" else list(range(10))
    registered = used[:-1]  # the last frame got no pose
    estimated = _similar(truth, 0.5, ROTATION, np.array([0.0, 1.0, 0.0]))
    out_frames, sources = [], {}
    for index, k in enumerate(registered):
        name = f"frame_{index + 1:05d}.png"  # process-data's naming, 1-based, in kept order
        sources[name] = f"video.mp4#{k}" if kind == "video" else f"frame_{k:05d}.png"
        out_frames.append({"file_path": f"images/{name}", "transform_matrix": estimated[k].tolist()})
        predicted = true_masks[f"frame_{k:05d}.png"].copy()
        if k == 2:
            predicted[:, :] = False  # one wrong mask: IoU 0
        _write(output / "masks" / name, predicted)
    (output / "transforms.json").write_text(json.dumps({"frames": out_frames}))
    (output / "process_data.json").write_text(json.dumps({"frames": sources, "summary": {"mask_method": "sfm-colour"}}))
    result = score_processed_scene(output, scene, expected=len(used))
    assert result.registered == len(registered) and result.expected == len(used)
    assert result.fraction_ok == pytest.approx(len(registered) / len(used))
    assert result.rotation_deg_max < 1e-5 and not result.unmatched_sources
    assert result.mask_method == "sfm-colour" and result.mask_iou_min == 0.0
    assert result.mask_iou_mean == pytest.approx((len(registered) - 1) / len(registered))
    assert set(result.mask_ious) == {f"frame_{k:05d}.png" for k in registered}
    assert view_name("video.mp4#17") == "frame_00017.png" and view_name("IMG_1.png") == "IMG_1.png"
