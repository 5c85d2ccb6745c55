"""Multiscale copies ``images_2/4/8`` and ``masks_2/4/8``, as nerfstudio's dataparser expects.

nerfstudio's ``NerfstudioDataParser(downscale_factor=N)`` reads ``images_N/<same name>`` and
``masks_N/<same name>`` and scales the intrinsics by 1/N with floor-rounded sizes. We crop the
right/bottom remainder (fewer than N pixels) and average N x N blocks (area filter), so a
downscaled pixel i covers original pixels [iN, iN + N) and x_small = x_full / N holds exactly.
Masks take the majority of each block (ties count as inside).
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable, List, Sequence

import numpy as np
from jaxtyping import Bool, UInt8
from PIL import Image

from tomato_nerf.capture.progress import progress_bar

DEFAULT_FACTORS = (2, 4, 8)


def downscale_image(image: UInt8[np.ndarray, "h w c"], factor: int) -> UInt8[np.ndarray, "h2 w2 c"]:
    """Mean of each ``factor`` x ``factor`` block (area filter), remainder rows/columns cropped."""
    h, w = image.shape[0] // factor, image.shape[1] // factor
    blocks = image[: h * factor, : w * factor].astype(np.float64)
    blocks = blocks.reshape(h, factor, w, factor, *image.shape[2:]).mean(axis=(1, 3))
    return np.clip(np.round(blocks), 0, 255).astype(np.uint8)


def downscale_mask(mask: Bool[np.ndarray, "h w"], factor: int) -> Bool[np.ndarray, "h2 w2"]:
    """Majority vote of each ``factor`` x ``factor`` block (at least half inside -> inside)."""
    h, w = mask.shape[0] // factor, mask.shape[1] // factor
    blocks = mask[: h * factor, : w * factor].reshape(h, factor, w, factor)
    return blocks.mean(axis=(1, 3)) >= 0.5


def write_pyramid(
    scene_dir: Path,
    names: Sequence[str],
    factors: Iterable[int] = DEFAULT_FACTORS,
    folder: str = "images",
    is_mask: bool = False,
) -> List[Path]:
    """Write ``<folder>_<f>/<name>`` for every factor from ``<folder>/<name>``; returns the folders."""
    factors = [int(f) for f in factors if int(f) > 1]
    outputs = [scene_dir / f"{folder}_{f}" for f in factors]
    for output in outputs:
        output.mkdir(parents=True, exist_ok=True)
    if not factors:
        return outputs
    with progress_bar() as progress:
        for name in progress.track(list(names), description=f"Writing {folder}_{{{','.join(map(str, factors))}}}"):
            with Image.open(scene_dir / folder / name) as source:
                array = np.asarray(source.convert("L") if is_mask else source)
            for factor, output in zip(factors, outputs):
                if is_mask:
                    small = downscale_mask(array > 127, factor).astype(np.uint8) * 255
                else:
                    small = downscale_image(array, factor)
                Image.fromarray(small).save(output / name)
    return outputs
