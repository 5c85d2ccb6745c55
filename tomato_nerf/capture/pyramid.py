"""Multiscale copies ``images_2/4/8`` and ``masks_2/4/8``, as nerfstudio's dataparser expects.

nerfstudio's ``NerfstudioDataParser(downscale_factor=N)`` reads ``images_N/<same name>`` and
``masks_N/<same name>`` and scales the intrinsics by 1/N with floor-rounded sizes. We crop the
right/bottom remainder (fewer than N pixels) and average N x N blocks (area filter), so a
downscaled pixel i covers original pixels [iN, iN + N) and x_small = x_full / N holds exactly.
Masks take the majority of each block (ties count as inside). Both are the training pyramid's own
functions (:mod:`tomato_nerf.data.multiscale`), so images_N on disk equal the in-memory scales.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable, List, Sequence

import numpy as np
from PIL import Image

from tomato_nerf.progress import progress_bar

DEFAULT_FACTORS = (2, 4, 8)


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
    # Imported here: it pulls in nerfstudio's cameras (torch.jit warnings), which process-data's start must not pay.
    import torch

    from tomato_nerf.data.multiscale import area_downscale, downscale_mask

    with progress_bar() as progress:
        for name in progress.track(list(names), description=f"Writing {folder}_{{{','.join(map(str, factors))}}}"):
            with Image.open(scene_dir / folder / name) as source:
                array = np.array(source.convert("L") if is_mask else source)  # a writable copy: torch warns on PIL's buffer
            pixels = torch.from_numpy(array)
            for factor, output in zip(factors, outputs):
                if is_mask:
                    small = downscale_mask(pixels > 127, factor).numpy().astype(np.uint8) * 255
                elif pixels.ndim == 3:
                    small = area_downscale(pixels, factor).numpy()
                else:  # a grey image: area_downscale wants h w c
                    small = area_downscale(pixels[..., None], factor).numpy()[..., 0]
                Image.fromarray(small).save(output / name)
    return outputs
