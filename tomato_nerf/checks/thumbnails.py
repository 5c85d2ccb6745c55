"""Images and masks looked at small, for the content checks: one colour? how much plant? the pooled mask.

A JPEG is decoded at reduced size (``draft``), a mask once; frames are read on a few threads (PIL releases
the GIL while decoding).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np

CONSTANT_IMAGE_RANGE = 2
"""An image whose thumbnail's values span at most this many levels (of 255) in every channel is one colour
(2 absorbs JPEG ringing)."""
THUMBNAIL_SIZE = 64
"""Images and masks are looked at (and the masks carved) at most ~this many pixels on a side."""


@dataclass
class Thumbnail:
    constant: bool
    coverage: float
    """Fraction of plant pixels of the mask (1.0 without masks)."""
    mask: Optional[np.ndarray] = None
    """The boolean mask max-pooled by ``factor`` to ~:data:`THUMBNAIL_SIZE` px (None without masks)."""
    factor: int = 1


def read_thumbnails(root: Path, frames: List[Dict[str, Any]], has_masks: bool) -> List[Thumbnail]:
    """Each frame's :class:`Thumbnail`, decoded on a few threads (PIL releases the GIL while decoding)."""

    def read(k: int) -> Thumbnail:
        frame = frames[k]
        constant = is_constant(root / frame["file_path"])
        if not has_masks:
            return Thumbnail(constant, 1.0)
        mask = read_mask(root / str(frame["mask_path"]))
        factor = max(1, max(mask.shape) // THUMBNAIL_SIZE)
        return Thumbnail(constant, float(mask.mean()), block_any(mask, factor), factor)

    with ThreadPoolExecutor(max_workers=4) as pool:
        return list(pool.map(read, range(len(frames))))


def is_constant(path: Path) -> bool:
    """The image is one colour: every channel of its thumbnail spans at most :data:`CONSTANT_IMAGE_RANGE` levels."""
    from PIL import Image

    with Image.open(path) as image:
        image.draft(image.mode, (THUMBNAIL_SIZE, THUMBNAIL_SIZE))  # JPEG: decoded at 1/2..1/8 size; others: no-op
        small = image.reduce(max(1, max(image.size) // THUMBNAIL_SIZE))
        values = np.asarray(small).reshape(-1, len(small.getbands())).astype(np.int32)
    return bool((values.max(axis=0) - values.min(axis=0)).max() <= CONSTANT_IMAGE_RANGE)


def read_mask(path: Path) -> np.ndarray:
    """A mask as nerfstudio reads it: a pixel is plant when it is not 0."""
    from PIL import Image

    with Image.open(path) as mask:
        return np.asarray(mask) != 0


def block_any(mask: np.ndarray, factor: int) -> np.ndarray:
    """A boolean mask max-pooled by ``factor`` (a block holding any plant pixel is plant)."""
    if factor == 1:
        return mask.astype(bool)
    height, width = mask.shape
    rows, cols = -(-height // factor), -(-width // factor)
    padded = np.zeros((rows * factor, cols * factor), dtype=bool)
    padded[:height, :width] = mask
    return padded.reshape(rows, factor, cols, factor).any(axis=(1, 3))
