"""How to score poses that process-data recovered from rendered tomato views against the true ones.

Measured on make_scene's tomato orbit (seed 0, supersample 3, 2 busy cores): 32 views at 320 px
register all views with rotation errors < 0.4 deg and centre errors < 1 % of the orbit radius; 24
views at 320 px register 18, and supersample 1 (aliased renders) registers 5 to 8. The greenhouse
background lies at infinity (no parallax), so only the plant and pot constrain the cameras' positions.
The scoring itself lives in tomato_nerf.metrics.capture_scoring (re-exported here); encode_video stays.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tomato_nerf.metrics.capture_scoring import (  # noqa: F401  (re-exported for the capture tests)
    aligned_pose_errors,
    mask_iou,
    recovered_poses,
    score,
    score_processed_scene,
    true_poses,
)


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


TEST_SEEDS = (3, 4)
"""Seeds the capture tests may tune on; benchmarks/capture_greenhouse.py reports seeds 101 and 102."""


def greenhouse_capture(folder: Path, texture: str = "random", seed: int = 3, video: bool = False, views: int = 40, res: int = 256):
    """A greenhouse-like capture as the benchmark renders it (near floor / walls / look-alike neighbours,
    supersample 3): ``texture`` random or regular; ``video``: twice the views on a hand-held path
    (``wobble`` 3 cm) with ``video.mp4`` (frame k = view k; process it with ``--every 2``).
    ~5 min per 40 views at 256 px on 2 busy cores: share it with a session-scoped fixture."""
    from tomato_nerf.synth import make_scene

    return make_scene(
        folder, kind="tomato", views=2 * views if video else views, res=res, seed=seed, gt_points=5000,
        background="near", background_texture=texture, video=video, wobble=0.03 if video else 0.0,
    )
