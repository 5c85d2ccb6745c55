"""How to score poses that process-data recovered from rendered tomato views against the true ones.

Measured on make_scene's tomato orbit (seed 0, supersample 3, 2 busy cores): 32 views at 320 px
register all views with rotation errors < 0.4 deg and centre errors < 1 % of the orbit radius; 24
views at 320 px register 18, and supersample 1 (aliased renders) registers 5 to 8. The greenhouse
background lies at infinity (no parallax), so only the plant and pot constrain the cameras' positions.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Dict, Tuple

import numpy as np



def true_poses(scene: Path) -> Dict[str, np.ndarray]:
    """{image file name: OpenGL camera-to-world} of a synth scene."""
    transforms = json.loads((scene / "transforms.json").read_text())
    return {Path(f["file_path"]).name: np.array(f["transform_matrix"]) for f in transforms["frames"]}


def recovered_poses(output: Path) -> Dict[str, np.ndarray]:
    """{source of the frame (as process_data.json records it): camera-to-world} of a processed scene."""
    transforms = json.loads((output / "transforms.json").read_text())
    sources = json.loads((output / "process_data.json").read_text())["frames"]
    return {sources[Path(f["file_path"]).name]: np.array(f["transform_matrix"]) for f in transforms["frames"]}


def aligned_pose_errors(estimated: np.ndarray, true: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """(rotation error in degrees, centre distance) per view after aligning the estimated camera centres to
    the true ones by a similarity (Umeyama 1991, scikit-image's ``SimilarityTransform``).

    Both are (n, 4, 4) camera-to-world in the same axis convention; rotations are compared as
    R_true^T (R_align R_est), so a constant world rotation does not count as error.
    """
    from scipy.spatial.transform import Rotation
    from skimage.transform import SimilarityTransform

    similarity = SimilarityTransform.from_estimate(estimated[:, :3, 3], true[:, :3, 3])
    scaled_rotation, translation = similarity.params[:3, :3], similarity.params[:3, 3]
    centres = estimated[:, :3, 3] @ scaled_rotation.T + translation
    relative = np.swapaxes(true[:, :3, :3], -1, -2) @ (scaled_rotation / similarity.scale) @ estimated[:, :3, :3]
    rotation_deg = np.degrees(Rotation.from_matrix(relative).magnitude())
    return rotation_deg, np.linalg.norm(centres - true[:, :3, 3], axis=-1)


def score(estimated: np.ndarray, true: np.ndarray, total: int, radius: float) -> dict:
    """Errors after a Umeyama similarity alignment of the camera centres.

    ``estimated``/``true``: (n, 4, 4) OpenGL camera-to-world of the n registered views; views that
    got no pose (``total - n``) count as failures in ``fraction_ok`` (under 1 deg and 1 % of ``radius``).
    """
    rotation_deg, position = aligned_pose_errors(np.asarray(estimated, float), np.asarray(true, float))
    relative = position / radius
    ok = (rotation_deg < 1.0) & (relative < 0.01)
    return {
        "registered": len(estimated),
        "rotation_deg_median": float(np.median(rotation_deg)),
        "rotation_deg_max": float(rotation_deg.max()),
        "position_rel_median": float(np.median(relative)),
        "position_rel_max": float(relative.max()),
        "fraction_ok": float(ok.sum() / total),
    }


def encode_video(image_dir: Path, video: Path, repeat: int = 5, fps: int = 30) -> int:
    """Write the images (name order) as an H.264 video, each frame ``repeat`` times; returns the frame count.

    CRF 12 ("visually lossless"), yuv444p so that colour is not subsampled; libx264 ships with PyAV.
    """
    import av
    from PIL import Image

    names = sorted(p for p in image_dir.iterdir() if p.suffix == ".png")
    count = 0
    with av.open(str(video), mode="w") as container:
        stream = container.add_stream("libx264", rate=fps)
        first = np.asarray(Image.open(names[0]).convert("RGB"))
        stream.height, stream.width = first.shape[:2]
        stream.pix_fmt = "yuv444p"
        stream.options = {"crf": "12", "preset": "fast"}
        for path in names:
            frame = av.VideoFrame.from_ndarray(np.asarray(Image.open(path).convert("RGB")), format="rgb24")
            for _ in range(repeat):
                for packet in stream.encode(frame):
                    container.mux(packet)
                count += 1
        for packet in stream.encode():
            container.mux(packet)
    return count
