"""Frames for structure-from-motion: from a phone video (every Nth frame) or from a folder of images.

The paper films a plant while circling it and keeps every 5th frame; this module does that with
PyAV (no ffmpeg binary), optionally drops blurry frames (variance of the Laplacian, Pertuz et al.
2013 "Analysis of focus measure operators": sharp images have strong second derivatives), caps the
count by uniform sub-sampling and resizes to a maximum long side with an area (box) filter.
Frames are written as ``frame_00001.png``, ... (nerfstudio's naming, 1-based, sortable).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Iterator, List, Optional, Sequence, Tuple

import numpy as np
from jaxtyping import Float, UInt8
from PIL import Image, ImageOps, UnidentifiedImageError
from skimage.color import rgb2gray
from skimage.filters import laplace

from tomato_nerf.progress import progress_bar
from tomato_nerf.errors import InputError

IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp")


def unit_rgb(image: np.ndarray) -> Float[np.ndarray, "h w 3"]:
    """A frame's RGB channels as float32 in [0, 1] (uint8 frames divided by 255, float frames as they are)."""
    image = np.asarray(image)[..., :3]
    return image.astype(np.float32) / 255.0 if image.dtype == np.uint8 else image.astype(np.float32)


def frame_name(index: int) -> str:
    """nerfstudio's frame file name for the 0-based ``index``: ``frame_00001.png`` for 0."""
    return f"frame_{index + 1:05d}.png"


@dataclass
class FrameSet:
    """The frames written to ``image_dir`` (sorted names) and where each came from."""

    image_dir: Path
    names: List[str]
    sources: List[str]
    """For each frame: the source file name, or ``"<video>#<frame index>"`` for a video."""
    sharpness: List[float]
    size: Tuple[int, int]
    """(width, height) of every frame."""
    num_candidates: int
    """Frames looked at before blur filtering and capping (video: every Nth frame)."""
    dropped_blurry: int
    source_size: Tuple[int, int]
    """(width, height) of the source images / video frames (upright), before resizing."""
    num_source_frames: int
    """Frames decoded from the video (images: the number of images)."""


def sharpness(image: UInt8[np.ndarray, "h w 3"]) -> float:
    """Variance of the Laplacian of the grey image in [0, 1]; low means blurry."""
    return float(laplace(rgb2gray(image)).var())


def resize_long_side(image: Image.Image, max_size: Optional[int]) -> Image.Image:
    """Shrink (never enlarge) so that max(w, h) <= max_size, with an area (box) filter."""
    if not max_size or max(image.size) <= max_size:
        return image
    scale = max_size / max(image.size)
    new_size = (max(1, round(image.size[0] * scale)), max(1, round(image.size[1] * scale)))
    return image.resize(new_size, Image.Resampling.BOX)


def list_images(folder: Path) -> List[Path]:
    """Image files directly inside ``folder``, sorted by name; InputError if none."""
    if not folder.exists():
        raise InputError("folder does not exist", path=folder, fix="pass the folder that holds the images")
    if not folder.is_dir():
        raise InputError("is not a folder", path=folder, fix="pass a folder of images (or use `process-data video`)")
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS)
    if not files:
        raise InputError(
            "holds no images", path=folder, fix=f"put {', '.join(IMAGE_EXTENSIONS)} files directly in this folder"
        )
    return files


def load_rgb(path: Path) -> Image.Image:
    """An RGB image, turned upright from its EXIF orientation (phones store rotated JPEGs)."""
    try:
        with Image.open(path) as image:
            image = ImageOps.exif_transpose(image)
            return image.convert("RGB")
    except (UnidentifiedImageError, OSError) as error:
        raise InputError(f"cannot be read as an image ({error})", path=path, fix="remove or replace the file") from None


def drop_blurry(scores: Sequence[float], min_ratio: float) -> np.ndarray:
    """Boolean keep-mask: frames with sharpness >= ``min_ratio`` x the median sharpness."""
    scores_array = np.asarray(scores, dtype=np.float64)
    if min_ratio <= 0 or len(scores_array) == 0:
        return np.ones(len(scores_array), dtype=bool)
    return scores_array >= min_ratio * float(np.median(scores_array))


def cap_uniformly(count: int, max_count: Optional[int]) -> np.ndarray:
    """Indices of at most ``max_count`` of ``count`` items, evenly spread, first and last included."""
    if not max_count or count <= max_count:
        return np.arange(count)
    return np.unique(np.round(np.linspace(0, count - 1, max_count)).astype(int))


def _select_and_rename(
    staged: List[Tuple[Path, str, float]], image_dir: Path, min_sharpness_ratio: float, max_frames: Optional[int]
) -> Tuple[List[str], List[str], List[float], int]:
    """Filter the staged candidate files (blur, cap) and rename the survivors frame_00001.png, ..."""
    keep = drop_blurry([s for _, _, s in staged], min_sharpness_ratio)
    dropped_blurry = int((~keep).sum())
    survivors = [item for item, k in zip(staged, keep) if k]
    survivors = [survivors[i] for i in cap_uniformly(len(survivors), max_frames)]
    chosen = {path for path, _, _ in survivors}
    for path, _, _ in staged:
        if path not in chosen:
            path.unlink()
    names, sources, scores = [], [], []
    for index, (path, source, score) in enumerate(survivors):
        name = frame_name(index)
        path.rename(image_dir / name)
        names.append(name)
        sources.append(source)
        scores.append(score)
    return names, sources, scores, dropped_blurry


def _open_video(path: Path):
    import av

    if not path.exists():
        raise InputError("video file does not exist", path=path, fix="check the path")
    if path.is_dir():
        raise InputError("is a folder, not a video", path=path, fix="use `process-data images` for a folder of images")
    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, OSError, UnicodeDecodeError) as error:
        raise InputError(f"cannot be read as a video ({error})", path=path, fix="pass an .mp4/.mov file") from None
    if not container.streams.video:
        container.close()
        raise InputError("holds no video stream", path=path, fix="pass an .mp4/.mov file with video")
    return container


def _decoded_frames(container, path: Path) -> Iterator[Tuple[int, np.ndarray, float]]:
    """(index, RGB array, rotation in degrees counter-clockwise) for every decoded frame."""
    import av

    stream = container.streams.video[0]
    stream.thread_type = "AUTO"
    try:
        for index, frame in enumerate(container.decode(stream)):
            rotation = float(getattr(frame, "rotation", 0) or 0)
            yield index, frame.to_ndarray(format="rgb24"), rotation
    except av.error.FFmpegError as error:
        raise InputError(f"video cannot be decoded ({error})", path=path, fix="re-export the video") from None


def extract_video_frames(
    video: Path,
    image_dir: Path,
    every: int = 5,
    min_sharpness_ratio: float = 0.0,
    max_frames: Optional[int] = None,
    max_size: Optional[int] = 1600,
) -> FrameSet:
    """Decode ``video`` and keep every ``every``-th frame (0, N, 2N, ...), written to ``image_dir``.

    Frames are turned upright using the stream's display matrix (phone portrait videos), resized
    to ``max_size`` on the long side, filtered for blur (``min_sharpness_ratio`` x median variance
    of the Laplacian; 0 keeps all) and capped to ``max_frames`` evenly spaced frames.
    """
    if every < 1:
        raise InputError(f"--every must be >= 1 (got {every})")
    container = _open_video(video)
    image_dir.mkdir(parents=True, exist_ok=True)
    stream = container.streams.video[0]
    total = int(stream.frames or 0) or None
    staged: List[Tuple[Path, str, float]] = []
    size: Optional[Tuple[int, int]] = None
    source_size: Tuple[int, int] = (0, 0)
    decoded = 0
    try:
        with progress_bar() as progress:
            task = progress.add_task("Decoding video frames", total=total)
            for index, array, rotation in _decoded_frames(container, video):
                progress.advance(task)
                decoded = index + 1
                if index % every:
                    continue
                quarter_turns = int(round(rotation / 90.0)) % 4
                if quarter_turns:
                    array = np.ascontiguousarray(np.rot90(array, k=quarter_turns))
                source_size = (array.shape[1], array.shape[0])
                image = resize_long_side(Image.fromarray(array), max_size)
                size = image.size
                path = image_dir / f"candidate_{index:07d}.png"
                image.save(path)
                staged.append((path, f"{video.name}#{index}", sharpness(np.asarray(image))))
    finally:
        container.close()
    if not staged or size is None:
        raise InputError("video holds no decodable frames", path=video, fix="re-export the video")
    names, sources, scores, dropped = _select_and_rename(staged, image_dir, min_sharpness_ratio, max_frames)
    return FrameSet(image_dir, names, sources, scores, size, len(staged), dropped, source_size, decoded)


def import_image_folder(
    folder: Path,
    image_dir: Path,
    min_sharpness_ratio: float = 0.0,
    max_frames: Optional[int] = None,
    max_size: Optional[int] = 1600,
) -> FrameSet:
    """Copy the images of ``folder`` (sorted by name) to ``image_dir`` as PNG frames.

    All images must share one size (after EXIF orientation): one camera is solved for all of them.
    """
    files = list_images(folder)
    sizes: Dict[Tuple[int, int], List[str]] = {}
    for path in files:
        try:
            with Image.open(path) as image:
                transposed = ImageOps.exif_transpose(image)
                sizes.setdefault(transposed.size, []).append(path.name)
        except (UnidentifiedImageError, OSError) as error:
            raise InputError(f"cannot be read as an image ({error})", path=path, fix="remove or replace the file") from None
    if len(sizes) > 1:
        described = ", ".join(f"{w}x{h} ({len(n)} images, e.g. {n[0]})" for (w, h), n in sizes.items())
        raise InputError(
            f"images of different sizes: {described}", path=folder, fix="use images from one camera at one resolution"
        )
    source_size = next(iter(sizes))
    image_dir.mkdir(parents=True, exist_ok=True)
    staged: List[Tuple[Path, str, float]] = []
    size: Tuple[int, int] = source_size
    with progress_bar() as progress:
        for index, path in enumerate(progress.track(files, description="Reading images")):
            image = resize_long_side(load_rgb(path), max_size)
            size = image.size
            target = image_dir / f"candidate_{index:07d}.png"
            image.save(target)
            staged.append((target, path.name, sharpness(np.asarray(image))))
    names, sources, scores, dropped = _select_and_rename(staged, image_dir, min_sharpness_ratio, max_frames)
    return FrameSet(image_dir, names, sources, scores, size, len(files), dropped, source_size, len(files))


def read_frames(image_dir: Path, names: Sequence[str]) -> Iterator[Float[np.ndarray, "h w 3"]]:
    """The frames as float RGB arrays in [0, 1], in ``names`` order."""
    for name in names:
        yield np.asarray(Image.open(image_dir / name).convert("RGB"), dtype=np.float32) / 255.0
