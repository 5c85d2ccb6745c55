"""``tomato-nerf synth --video``: the rendered views as an H.264 video, one video frame per view.

Frame ``k`` of ``video.mp4`` (0-based, decode order) is view ``k`` (``images/frame_{k:05d}.png``, the
``k``-th entry of ``transforms.json``'s frames), in orbit order. ``tomato-nerf process-data video
video.mp4 DEST --every N`` keeps frames ``0, N, 2N, ...`` and records their source as ``video.mp4#k``
in ``DEST/process_data.json``, so the source ``video.mp4#k`` is view ``k``.

libx264 (shipped with PyAV, no ffmpeg binary) at constant rate factor ``VIDEO_CRF`` in yuv444p (no colour
subsampling), ``VIDEO_FPS`` frames per second.
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType
from typing import Optional

import numpy as np
from jaxtyping import UInt8

VIDEO_FILE = "video.mp4"
VIDEO_CRF = 14
VIDEO_FPS = 30


def view_of_video_source(source: str) -> int:
    """The view index of a process-data video source ``"<video>#<frame index>"`` (frame k = view k)."""
    return int(source.rsplit("#", 1)[1])


class VideoWriter:
    """Append RGB frames of one size to an H.264 file; use as a context manager (flushes on exit)."""

    def __init__(self, path: Path, fps: int = VIDEO_FPS, crf: int = VIDEO_CRF):
        import av

        self.path, self.frames = Path(path), 0
        self._container = av.open(str(self.path), mode="w")
        self._stream = self._container.add_stream("libx264", rate=fps)
        self._stream.pix_fmt = "yuv444p"
        self._stream.options = {"crf": str(crf), "preset": "medium"}
        self._size: Optional[tuple[int, int]] = None

    def write(self, rgb: UInt8[np.ndarray, "h w 3"]) -> None:
        import av

        if self._size is None:
            self._size = rgb.shape[:2]
            self._stream.height, self._stream.width = self._size
        elif rgb.shape[:2] != self._size:
            raise ValueError(f"frame size {rgb.shape[:2]} differs from the first frame's {self._size}")
        for packet in self._stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        if self._container is None:
            return
        if self._size is not None:
            for packet in self._stream.encode():
                self._container.mux(packet)
        self._container.close()
        self._container = None

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, kind: Optional[type], value: Optional[BaseException], traceback: Optional[TracebackType]) -> None:
        self.close()
