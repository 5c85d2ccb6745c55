"""Score a scene that ``tomato-nerf process-data`` wrote against the synthetic scene it was made from.

Poses: the recovered camera centres are aligned to the true ones by a similarity (Umeyama 1991,
scikit-image's ``SimilarityTransform``: scale ``s``, rotation ``R``, offset ``t`` minimising
``sum_k |s R c_k + t - c*_k|^2``); then per view the rotation error is the angle of
``R_true^T R R_est`` and the position error ``|s R c_k + t - c*_k|``, reported as a fraction of the true
orbit radius. A view is *ok* when both are under 1 deg and 1 %; views that got no pose are failures.

Masks: per registered frame, the IoU ``|A & B| / |A | B|`` of ``DEST/masks/<frame>`` with the true target
mask ``SCENE/masks/<view>`` (255 = plant or pot; neighbours are background).

Which view a processed frame is: ``DEST/process_data.json``'s ``"frames"`` maps each registered frame name
to its source, the image file name (``process-data images``) or ``"<video>#<k>"`` (``process-data video``;
frame ``k`` of a synth ``video.mp4`` is view ``k``, :mod:`tomato_nerf.synth.video`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np
from jaxtyping import Bool, Float

from tomato_nerf.capture.camera_set import aligned_pose_errors  # noqa: F401  (also part of this module's API)

OK_ROTATION_DEG = 1.0
OK_POSITION_FRACTION = 0.01


def true_poses(scene: Path) -> Dict[str, np.ndarray]:
    """{image file name: OpenGL camera-to-world} of a synth scene."""
    transforms = json.loads((Path(scene) / "transforms.json").read_text())
    return {Path(f["file_path"]).name: np.array(f["transform_matrix"]) for f in transforms["frames"]}


def recovered_poses(output: Path) -> Dict[str, np.ndarray]:
    """{source of the frame (as process_data.json records it): camera-to-world} of a processed scene."""
    output = Path(output)
    transforms = json.loads((output / "transforms.json").read_text())
    sources = json.loads((output / "process_data.json").read_text())["frames"]
    return {sources[Path(f["file_path"]).name]: np.array(f["transform_matrix"]) for f in transforms["frames"]}


def view_name(source: str) -> str:
    """The synth view file a process-data source is: an image name as is, ``"<video>#<k>"`` -> view k's file."""
    if "#" in source:
        from tomato_nerf.synth.scene import FRAME_FILE
        from tomato_nerf.synth.video import view_of_video_source

        return FRAME_FILE.format(view_of_video_source(source))
    return Path(source).name


def score(estimated: np.ndarray, true: np.ndarray, total: int, radius: float) -> dict:
    """Errors after a Umeyama similarity alignment of the camera centres.

    ``estimated``/``true``: (n, 4, 4) OpenGL camera-to-world of the n registered views; views that
    got no pose (``total - n``) count as failures in ``fraction_ok`` (under 1 deg and 1 % of ``radius``).
    Fewer than 3 registered views cannot be aligned: every view then counts as failed (errors NaN).
    """
    estimated, true = np.asarray(estimated, float), np.asarray(true, float)
    if len(estimated) < 3:
        nan = float("nan")
        return {
            "registered": len(estimated),
            "rotation_deg_median": nan,
            "rotation_deg_max": nan,
            "position_rel_median": nan,
            "position_rel_max": nan,
            "fraction_ok": 0.0,
        }
    rotation_deg, position = aligned_pose_errors(estimated, true)
    relative = position / radius
    ok = (rotation_deg < OK_ROTATION_DEG) & (relative < OK_POSITION_FRACTION)
    return {
        "registered": len(estimated),
        "rotation_deg_median": float(np.median(rotation_deg)),
        "rotation_deg_max": float(rotation_deg.max()),
        "position_rel_median": float(np.median(relative)),
        "position_rel_max": float(relative.max()),
        "fraction_ok": float(ok.sum() / total),
    }


def mask_iou(predicted: Bool[np.ndarray, "..."], truth: Bool[np.ndarray, "..."]) -> float:
    """Intersection over union of two boolean masks (1 when both are empty)."""
    predicted, truth = np.asarray(predicted, bool), np.asarray(truth, bool)
    union = np.logical_or(predicted, truth).sum()
    return 1.0 if union == 0 else float(np.logical_and(predicted, truth).sum() / union)


def _read_mask(path: Path) -> np.ndarray:
    """A single-channel 0/255 (or 0/1) mask as booleans; the first channel of a colour image."""
    from PIL import Image

    with Image.open(path) as image:
        array = np.asarray(image)
    if array.ndim == 3:
        array = array[..., 0]
    return array >= 128 if array.max() > 1 else array > 0


def _resized(mask: np.ndarray, shape: Tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour resize of a boolean mask to ``shape`` (process-data may shrink frames)."""
    if mask.shape == shape:
        return mask
    rows = np.minimum((np.arange(shape[0]) + 0.5) * mask.shape[0] / shape[0], mask.shape[0] - 1).astype(int)
    cols = np.minimum((np.arange(shape[1]) + 0.5) * mask.shape[1] / shape[1], mask.shape[1] - 1).astype(int)
    return mask[rows][:, cols]


@dataclass
class CaptureScore:
    """How well a processed scene matches its synth scene (see the module docstring)."""

    expected: int
    """Views process-data was given (video: the frames ``--every N`` keeps)."""
    registered: int
    fraction_ok: float
    rotation_deg_median: float
    rotation_deg_max: float
    position_rel_median: float
    """Median centre error as a fraction of the true orbit radius."""
    position_rel_max: float
    mask_method: Optional[str] = None
    mask_iou_mean: Optional[float] = None
    mask_iou_min: Optional[float] = None
    mask_ious: Dict[str, float] = field(default_factory=dict)
    """{true view file: IoU} over the registered frames that have a mask."""
    unmatched_sources: List[str] = field(default_factory=list)
    """Sources that are not views of the scene (should be empty)."""

    def row(self) -> dict:
        """The scalar fields (no per-view IoUs), for a JSON results row."""
        out = asdict(self)
        out.pop("mask_ious")
        return out


def matched_poses(output: Path, scene: Path) -> Tuple[Float[np.ndarray, "n 4 4"], Float[np.ndarray, "n 4 4"], List[str]]:
    """(estimated, true) camera-to-world of the processed frames that are views of ``scene``, in view order, and
    the sources that are not."""
    truth = true_poses(scene)
    recovered = recovered_poses(output)
    keys = sorted(recovered, key=lambda source: view_name(source))
    matched = [k for k in keys if view_name(k) in truth]
    unmatched = [k for k in keys if view_name(k) not in truth]
    if not matched:
        return np.zeros((0, 4, 4)), np.zeros((0, 4, 4)), unmatched
    return np.stack([recovered[k] for k in matched]), np.stack([truth[view_name(k)] for k in matched]), unmatched


def export_to_truth(output: Path, scene: Path) -> Float[np.ndarray, "4 4"]:
    """The similarity taking a cloud that ``ns-export --save-world-frame True`` wrote for a run on the processed
    scene ``output`` into the synth ``scene``'s true frame: ``S A``, with A the processed transforms.json's
    ``applied_transform`` (the exporter writes the frame before it) and S the Umeyama similarity from the
    recovered camera centres to the true ones (the gauge a reconstruction cannot know: scale, rotation, offset)."""
    from skimage.transform import SimilarityTransform

    estimated, true, _ = matched_poses(output, scene)
    if len(estimated) < 3:
        raise ValueError(f"{output}: fewer than 3 registered views of {scene}: no alignment")
    applied = np.eye(4)
    meta = json.loads((Path(output) / "transforms.json").read_text())
    if "applied_transform" in meta:
        applied[:3, :] = np.asarray(meta["applied_transform"], dtype=np.float64)[:3, :]
    similarity = SimilarityTransform.from_estimate(estimated[:, :3, 3], true[:, :3, 3])
    return similarity.params @ applied


def score_processed_scene(output: Path, scene: Path, expected: Optional[int] = None) -> CaptureScore:
    """Score ``output`` (a process-data scene) against ``scene`` (the synth scene its frames came from).

    ``expected``: how many views process-data was given (default: the scene's view count); registered
    views beyond the poses are failures. Poses are scored over the registered frames, masks over the
    registered frames that ``output/masks`` holds.
    """
    output, scene = Path(output), Path(scene)
    meta = json.loads((scene / "scene.json").read_text())
    expected = int(meta["views"]) if expected is None else int(expected)
    record = json.loads((output / "process_data.json").read_text())
    estimated, true, unmatched = matched_poses(output, scene)
    result = score(estimated, true, expected, float(meta["orbit_radius"]))
    ious: Dict[str, float] = {}
    for name, source in sorted(record.get("frames", {}).items()):
        predicted, true_mask = output / "masks" / name, scene / "masks" / view_name(source)
        if predicted.exists() and true_mask.exists():
            p = _read_mask(predicted)
            ious[view_name(source)] = mask_iou(p, _resized(_read_mask(true_mask), p.shape))
    values = np.array(list(ious.values()))
    summary = record.get("summary", {})
    return CaptureScore(
        expected=expected,
        mask_method=summary.get("mask_method"),
        mask_iou_mean=float(values.mean()) if len(values) else None,
        mask_iou_min=float(values.min()) if len(values) else None,
        mask_ious=ious,
        unmatched_sources=unmatched,
        **result,
    )
