"""Rendered tomato scenes for the SfM tests, and how to score recovered poses against the truth.

``tomato_nerf.synth.make_scene`` draws its greenhouse background "at infinity" (a function of the
ray direction only, floor included). Such texture has no parallax: it fixes camera rotations but
says nothing about positions, and COLMAP cannot initialise from it (its pairs are classified
planar/panoramic) - 36 views at 224 px registered 5 to 28 views with errors of tens of degrees
(measured, see the capture report). A phone capture sees a real floor. :func:`orbit_scene`
therefore renders with the floor below the ray's hit on the ground plane z = 0 (the pot base),
textured with the scene's own 3D noise, so the floor has true parallax; the plant, pot, cameras,
masks and poses are make_scene's, unchanged.
"""

from __future__ import annotations

import json
from contextlib import contextmanager
from pathlib import Path
from typing import Dict, Iterator

import numpy as np
import pytest

from tomato_nerf.capture.align import PoseErrors, aligned_pose_errors


@contextmanager
def finite_floor() -> Iterator[None]:
    """Patch the synth renderer so that downward background rays hit a textured plane z = 0."""
    from tomato_nerf.synth import render

    original = render.Renderer.radiance

    def radiance(self, hits, grid):
        out = original(self, hits, grid)
        background = np.flatnonzero(hits.group.reshape(-1) < 0)
        origin, direction = grid.rays_at(background)
        origin = np.broadcast_to(origin, direction.shape)
        down = direction[:, 2] < -1e-3
        rays, origin, direction = background[down], origin[down], direction[down]
        points = origin - (origin[:, 2] / direction[:, 2])[:, None] * direction
        noise = self.materials
        albedo = np.array([0.52, 0.49, 0.45], dtype=np.float32)
        colour = albedo * (1.0 + 0.25 * noise.far(points) + 0.15 * noise.grit(0.2 * points))[:, None]
        out[rays] = render.srgb_to_linear(np.clip(colour, 0.0, 1.0))
        return out

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(render.Renderer, "radiance", radiance)
        yield


def orbit_scene(path: Path, views: int, res: int, seed: int = 0):
    """make_scene's tomato orbit with a parallax-correct floor (see the module docstring)."""
    from tomato_nerf.synth import make_scene

    with finite_floor():
        return make_scene(path, kind="tomato", views=views, res=res, seed=seed, gt_points=2000)


def true_poses(scene: Path) -> Dict[str, np.ndarray]:
    """{image file name: OpenGL camera-to-world} of a synth scene."""
    transforms = json.loads((scene / "transforms.json").read_text())
    return {Path(f["file_path"]).name: np.array(f["transform_matrix"]) for f in transforms["frames"]}


def recovered_poses(output: Path) -> Dict[str, np.ndarray]:
    """{source of the frame (as process_data.json records it): camera-to-world} of a processed scene."""
    transforms = json.loads((output / "transforms.json").read_text())
    sources = json.loads((output / "process_data.json").read_text())["frames"]
    return {sources[Path(f["file_path"]).name]: np.array(f["transform_matrix"]) for f in transforms["frames"]}


def score(estimated: np.ndarray, true: np.ndarray, total: int, radius: float) -> dict:
    """Errors after a Umeyama similarity alignment of the camera centres.

    ``estimated``/``true``: (n, 4, 4) OpenGL camera-to-world of the n registered views; views that
    got no pose (``total - n``) count as failures in ``fraction_ok`` (under 1 deg and 1 % of ``radius``).
    """
    errors: PoseErrors = aligned_pose_errors(estimated, true)
    relative = errors.position / radius
    ok = (errors.rotation_deg < 1.0) & (relative < 0.01)
    return {
        "registered": len(estimated),
        "rotation_deg_median": float(np.median(errors.rotation_deg)),
        "rotation_deg_max": float(errors.rotation_deg.max()),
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
