"""Every training pixel at every scale, in one flat uint8 table, sampled uniformly.

The pool is a list of blocks, one per (scale, image), stored scale-major: block ``k * N + i`` is image i
downscaled by ``scales[k]``; its pixels are row-major after ``offsets[block]``. So a flat pixel index is
turned back into (block, y, x) with one ``searchsorted``, and no per-pixel index table is stored
(1 byte per channel per pixel, plus 1 for the mask).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import cached_property
from typing import Iterable, Optional, Sequence, Tuple

import torch
from jaxtyping import Bool, Float, Int, UInt8
from torch import Tensor

from nerfstudio.utils.rich_utils import CONSOLE

from tomato_nerf.data.multiscale import area_downscale, downscale_mask
from tomato_nerf.data.plant_dataset import PlantDataset
from tomato_nerf.errors import InputError
from tomato_nerf.progress import progress_bar


@dataclass
class PixelPool:
    """Flat pixel storage over (scale, image) blocks; see the module docstring for the layout."""

    colors: Optional[UInt8[Tensor, "p c"]]
    """Straight (not premultiplied) colours, RGB or RGBA (None in a layout-only pool: rays, no colours)."""
    masks: Optional[Bool[Tensor, "p"]]
    """Plant silhouette per pixel (None when the scene has no masks)."""
    offsets: Int[Tensor, "b1"]
    """Start of each block in the flat table, plus the total at the end."""
    widths: Int[Tensor, "b"]
    heights: Int[Tensor, "b"]
    block_scales: Int[Tensor, "b"]
    block_images: Int[Tensor, "b"]
    """Index of the source image of each block."""
    loss_exponent: float = 2.0
    """p in the per-pixel loss weight s^p (see :attr:`block_loss_weights`)."""

    @property
    def num_pixels(self) -> int:
        return int(self.offsets[-1])

    @cached_property
    def block_loss_weights(self) -> Float[Tensor, "b"]:
        """w(s) = s^p / mean over all pixels of the pool (so the mean weight is 1).

        p = 2: s^2 is the full-resolution area one pixel covers, and every scale has the same total weight
        (Mip-NeRF's multiscale loss); p = 0: every pixel alike, so full resolution (3/4 of the pixels of a
        1, 2, 4, 8 pyramid) dominates.
        """
        weight = self.block_scales.double() ** self.loss_exponent
        counts = (self.offsets[1:] - self.offsets[:-1]).double()
        mean = float((weight * counts).sum() / counts.sum())
        return (weight / mean).float()

    def sample(self, num: int, generator: Optional[torch.Generator] = None) -> Int[Tensor, "n"]:
        """Uniform flat indices over the whole pool (every pixel, plant or background, equally likely)."""
        return torch.randint(self.num_pixels, (num,), generator=generator)

    def sample_finest(self, num: int, generator: Optional[torch.Generator] = None) -> Int[Tensor, "n"]:
        """Uniform flat indices over the blocks of the finest scale only (the first blocks: scale-major layout)."""
        finest = self.block_scales == self.block_scales.min()
        end = int(self.offsets[1:][finest].max())
        assert bool(finest[: int(finest.sum())].all()), "the finest scale's blocks come first"
        return torch.randint(end, (num,), generator=generator)

    def locate(self, flat: Int[Tensor, "n"]) -> Tuple[Int[Tensor, "n"], Int[Tensor, "n"], Int[Tensor, "n"]]:
        """(block, y, x) of flat pixel indices."""
        block = torch.searchsorted(self.offsets[1:], flat, right=True)
        local = flat - self.offsets[block]
        width = self.widths[block]
        return block, torch.div(local, width, rounding_mode="floor"), local % width


def pixel_layout(
    heights: Sequence[int], widths: Sequence[int], scales: Sequence[int], loss_exponent: float = 2.0
) -> PixelPool:
    """The block layout of every image at every scale with no pixels loaded: enough to draw rays the way training
    does (``ns-export`` samples training rays but needs no colours)."""
    num_images = len(heights)
    block_h = [height // scale for scale in scales for height in heights]
    block_w = [width // scale for scale in scales for width in widths]
    counts = torch.tensor([h * w for h, w in zip(block_h, block_w)], dtype=torch.int64)
    return PixelPool(
        colors=None,
        masks=None,
        offsets=torch.cat([torch.zeros(1, dtype=torch.int64), torch.cumsum(counts, 0)]),
        widths=torch.tensor(block_w, dtype=torch.int64),
        heights=torch.tensor(block_h, dtype=torch.int64),
        block_scales=torch.tensor([scale for scale in scales for _ in range(num_images)], dtype=torch.int64),
        block_images=torch.tensor([index for _ in scales for index in range(num_images)], dtype=torch.int64),
        loss_exponent=float(loss_exponent),
    )


def build_pixel_pool(
    views: Iterable[Tuple[UInt8[Tensor, "h w c"], Optional[Bool[Tensor, "h w"]]]],
    heights: Sequence[int],
    widths: Sequence[int],
    scales: Sequence[int],
    loss_exponent: float = 2.0,
) -> PixelPool:
    """Downscale every (image, mask) view to every scale and pack them (see :class:`PixelPool`).

    Args:
        views: one (uint8 image, optional bool mask) per image, in camera order, at full resolution.
        heights, widths: full-resolution size of each image (the cameras'), used to preallocate.
        scales: integer downscale factors, e.g. (1, 2, 4, 8).
        loss_exponent: p of the loss weights s^p (:attr:`PixelPool.block_loss_weights`).
    Raises:
        ValueError: when an image's size or channel count does not match the others / its camera.
    """
    pool = pixel_layout(heights, widths, scales, loss_exponent)
    num_images, offsets = len(heights), pool.offsets
    colors: Optional[Tensor] = None
    masks: Optional[Tensor] = None
    seen = 0
    for index, (image, mask) in enumerate(views):
        if index >= num_images:
            raise ValueError(f"more views than the {num_images} cameras")
        if tuple(image.shape[:2]) != (heights[index], widths[index]):
            raise ValueError(
                f"image {index} is {tuple(image.shape[:2])} (h, w) but its camera says {(heights[index], widths[index])}"
            )
        if colors is None:
            colors = torch.empty((int(offsets[-1]), image.shape[2]), dtype=torch.uint8)
            if mask is not None:
                masks = torch.empty(int(offsets[-1]), dtype=torch.bool)
        if image.shape[2] != colors.shape[1]:
            raise ValueError(f"image {index} has {image.shape[2]} channels, the first image {colors.shape[1]}")
        if (mask is None) != (masks is None):
            raise ValueError(f"image {index}: either every image has a mask or none has")
        for k, scale in enumerate(scales):
            block = k * num_images + index
            start, stop = int(offsets[block]), int(offsets[block + 1])
            colors[start:stop] = area_downscale(image, scale).reshape(-1, image.shape[2])
            if masks is not None:
                masks[start:stop] = downscale_mask(mask, scale).reshape(-1)
        seen += 1
    if colors is None or seen != num_images:
        raise ValueError(f"got {seen} views for {num_images} cameras")
    pool.colors, pool.masks = colors, masks
    return pool


def load_pixel_pool(dataset: PlantDataset, scales: Sequence[int], loss_exponent: float, split: str) -> PixelPool:
    """Every image (and mask) of ``dataset`` at every scale, with a progress bar and one log line.

    An alpha channel that is opaque everywhere says nothing about the plant: such a pool has no masks.
    """
    heights = [int(h) for h in dataset.cameras.height.view(-1)]
    widths = [int(w) for w in dataset.cameras.width.view(-1)]
    start = time.perf_counter()
    with progress_bar() as progress:
        task = progress.add_task(f"[green]Loading {split} images at scales {list(scales)}", total=len(dataset))
        try:
            pool = build_pixel_pool(
                dataset.views(lambda: progress.advance(task)), heights, widths, scales, loss_exponent
            )
        except ValueError as error:
            folder = dataset.image_filenames[0].parent if len(dataset) else None
            raise InputError(f"cannot build the {split} pixel pool: {error}", path=folder) from error
    if pool.masks is not None and not dataset.has_mask_files and bool(pool.masks.all()):
        pool.masks = None
    assert pool.colors is not None
    size_mb = (pool.colors.numel() + (pool.masks.numel() if pool.masks is not None else 0)) / 2**20
    CONSOLE.log(
        f"{split}: {len(dataset)} images x scales {list(scales)} = {pool.num_pixels:,} pixels "
        f"({size_mb:.0f} MiB, masks: {'yes' if pool.masks is not None else 'no'}) in {time.perf_counter() - start:.1f}s"
    )
    return pool
