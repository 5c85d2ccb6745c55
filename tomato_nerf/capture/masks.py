"""Plant masks: computed from colour with scikit-image, or supplied by the user and validated.

Colour segmentation on chromatic coordinates r, g, b = (R, G, B) / (R + G + B):
- foliage: excess green ExG = 2g - r - b (Woebbecke et al. 1995), Otsu threshold (Otsu 1979);
- red fruit: excess red ExR = 1.4r - g (Meyer & Neto 2008), Otsu threshold;
each threshold is used with hysteresis (weaker pixels join when connected to strong ones) and
floored so that an image without foliage (or fruit) does not get half of its
background labelled by Otsu. The union is cleaned by morphological closing and opening, holes are
filled and only the largest connected components are kept (the plant; specks of grass and
reflections are dropped). Masks are written as 8-bit PNGs, 255 = plant, 0 = background,
``masks/<image name>`` (nerfstudio samples rays where the mask is non-zero).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from jaxtyping import Bool, Float
from PIL import Image, UnidentifiedImageError
from scipy import ndimage
from skimage import filters, measure, morphology

from tomato_nerf.capture.frames import IMAGE_EXTENSIONS
from tomato_nerf.errors import InputError


@dataclass
class MaskOptions:
    """Colour-segmentation settings; thresholds are on chromatic indices in [-1, 2]."""

    min_exg: float = 0.05
    """Floor of the ExG threshold: pixels greener than this can be foliage."""
    min_exr: float = 0.5
    """Floor of the ExR threshold: pixels redder than this can be fruit."""
    min_brightness: float = 0.04
    """Pixels darker than this (mean of R, G, B in [0, 1]) have no reliable colour: background."""
    hysteresis: float = 0.5
    """Pixels above this x the Otsu threshold (but below it) count when connected to ones above it
    (hysteresis, Canny 1986): shaded leaf parts and stems attached to lit leaves."""
    smoothing: float = 0.004
    """Radius of the closing/opening disk, as a fraction of the image's long side."""
    keep_ratio: float = 0.05
    """Keep connected components with at least this fraction of the largest one's area."""


def chromatic_indices(image: Float[np.ndarray, "h w 3"]) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ExG, ExR, brightness) of an RGB image in [0, 1]."""
    total = image.sum(axis=-1)
    safe = np.maximum(total, 1e-6)[..., None]
    r, g, b = np.moveaxis(image / safe, -1, 0)
    return 2 * g - r - b, 1.4 * r - g, total / 3.0


def _otsu_or_floor(values: np.ndarray, floor: float) -> float:
    if values.size == 0 or np.ptp(values) < 1e-6:
        return floor
    return max(float(filters.threshold_otsu(values)), floor)


def plant_mask(image: Float[np.ndarray, "h w 3"], options: Optional[MaskOptions] = None) -> Bool[np.ndarray, "h w"]:
    """Foliage-or-fruit mask of one RGB image in [0, 1] (see the module docstring)."""
    options = options or MaskOptions()
    image = np.asarray(image, dtype=np.float32)
    if image.max() > 1.0:
        image = image / 255.0
    exg, exr, brightness = chromatic_indices(image[..., :3])
    lit = brightness >= options.min_brightness
    exg_high = _otsu_or_floor(exg[lit], options.min_exg)
    exr_high = _otsu_or_floor(exr[lit], options.min_exr)
    foliage = lit & filters.apply_hysteresis_threshold(exg, max(options.min_exg, options.hysteresis * exg_high), exg_high)
    fruit = lit & filters.apply_hysteresis_threshold(exr, max(options.min_exr, options.hysteresis * exr_high), exr_high)
    mask = foliage | fruit
    radius = max(1, int(round(options.smoothing * max(mask.shape))))
    disk = morphology.disk(radius)
    mask = morphology.opening(morphology.closing(mask, disk), disk)
    mask = morphology.remove_small_holes(mask, max_size=int(0.001 * mask.size) + 1)
    return keep_largest_components(mask, options.keep_ratio)


def keep_largest_components(mask: Bool[np.ndarray, "h w"], keep_ratio: float) -> Bool[np.ndarray, "h w"]:
    """Drop 8-connected components smaller than ``keep_ratio`` x the largest component."""
    labels = measure.label(mask, connectivity=2)
    if labels.max() == 0:
        return mask
    areas = np.bincount(labels.ravel())
    areas[0] = 0
    keep = areas >= keep_ratio * areas.max()
    keep[0] = False
    return keep[labels]


def refine_edges(
    image: Float[np.ndarray, "h w 3"], mask: Bool[np.ndarray, "h w"], window: int = 7, band: int = 1
) -> Bool[np.ndarray, "h w"]:
    """Relabel the pixels within ``band`` px of the mask's edge by the compositing model of a mixed pixel.

    An edge pixel of colour c is taken as c = alpha F + (1 - alpha) B, with F (B) the mean colour of the
    plant (background) pixels off the band in the ``window`` x ``window`` box around it; least squares
    gives alpha = (c - B) . (F - B) / |F - B|^2, and the pixel is plant when alpha > 1/2 (more than half
    of it is covered). Pixels without both kinds of neighbours, or with F ~ B, keep their label.
    """
    colours = np.asarray(image, dtype=np.float32)[..., :3]
    if colours.max() > 1.0:
        colours = colours / 255.0
    disk = morphology.disk(band)
    edge = morphology.dilation(mask, disk) & ~morphology.erosion(mask, disk)
    weights = [(mask & ~edge).astype(np.float32), (~mask & ~edge).astype(np.float32)]
    totals = [ndimage.uniform_filter(w, window) for w in weights]
    means = [
        np.stack([ndimage.uniform_filter(colours[..., i] * w, window) for i in range(3)], axis=-1) / np.maximum(t, 1e-6)[..., None]
        for w, t in zip(weights, totals)
    ]
    plant, background = means
    difference = plant - background
    squared = (difference * difference).sum(axis=-1)
    alpha = ((colours - background) * difference).sum(axis=-1) / np.maximum(squared, 1e-6)
    decidable = edge & (totals[0] > 0) & (totals[1] > 0) & (squared > 1e-4)
    refined = mask.copy()
    refined[decidable] = alpha[decidable] > 0.5
    return refined


def save_mask(path: Path, mask: Bool[np.ndarray, "h w"]) -> None:
    Image.fromarray(mask.astype(np.uint8) * 255).save(path)


def load_mask(path: Path) -> Bool[np.ndarray, "h w"]:
    """A single-channel mask: 0/1 masks are read as is, others as >= 128 (0/255 PNGs)."""
    with Image.open(path) as image:
        array = np.asarray(image)
    if array.ndim != 2:
        raise InputError(
            f"mask has {array.shape[-1]} channels; masks must be single-channel (0 = background, 255 = plant)",
            path=path, fix="save the masks as greyscale PNGs",
        )
    return array >= 128 if array.max() > 1 else array > 0


def match_user_masks(mask_dir: Path, sources: Sequence[str], names: Sequence[str], source_count: int) -> Dict[str, Path]:
    """{frame name: mask file}: by source stem, else by frame stem, else by sorted order.

    ``sources`` are the source names of the kept frames, ``source_count`` the number of source
    images (before blur filtering / capping), which a folder matched by order must hold exactly.
    """
    if not mask_dir.is_dir():
        raise InputError("masks folder does not exist", path=mask_dir, fix="pass the folder holding one mask per image")
    files = sorted(p for p in mask_dir.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS)
    if not files:
        raise InputError("masks folder holds no images", path=mask_dir, fix="put one greyscale PNG per image here")
    by_stem = {p.stem: p for p in files}
    source_stems = [Path(s).stem for s in sources]
    if all(stem in by_stem for stem in source_stems):
        return {name: by_stem[stem] for name, stem in zip(names, source_stems)}
    if all(Path(name).stem in by_stem for name in names):
        return {name: by_stem[Path(name).stem] for name in names}
    if len(files) != source_count:
        raise InputError(
            f"{len(files)} masks for {source_count} images (and their names do not match the images')",
            path=mask_dir, fix="give exactly one mask per image, named like the image",
        )
    if source_count != len(names):
        raise InputError(
            "masks matched by order, but some frames were dropped (blur filter / --max-frames)",
            path=mask_dir, fix="name each mask like its image",
        )
    return dict(zip(names, files))


def user_mask(path: Path, source_size: Tuple[int, int], frame_size: Tuple[int, int]) -> Bool[np.ndarray, "h w"]:
    """Load and validate one user mask (same size as its source image), resized (nearest) to the frame."""
    try:
        with Image.open(path) as image:
            size = image.size
    except (UnidentifiedImageError, OSError) as error:
        raise InputError(f"mask cannot be read ({error})", path=path) from None
    if size != tuple(source_size) and size != tuple(frame_size):
        raise InputError(
            f"mask is {size[0]}x{size[1]} but its image is {source_size[0]}x{source_size[1]}",
            path=path, fix="masks must have the size of their images",
        )
    mask = load_mask(path)
    if size != tuple(frame_size):
        mask = np.asarray(Image.fromarray(mask).resize(tuple(frame_size), Image.Resampling.NEAREST))
    return mask


def contact_sheet(
    images: Sequence[Float[np.ndarray, "h w 3"]], masks: Sequence[Bool[np.ndarray, "h w"]], columns: int = 4, thumb: int = 320
) -> Image.Image:
    """A grid of thumbnails: background dimmed and tinted blue, plant outlined in magenta."""
    tiles: List[np.ndarray] = []
    for image, mask in zip(images, masks):
        scale = thumb / max(image.shape[:2])
        size = (max(1, round(image.shape[1] * scale)), max(1, round(image.shape[0] * scale)))
        rgb = np.asarray(Image.fromarray((np.clip(image, 0, 1) * 255).astype(np.uint8)).resize(size, Image.Resampling.BOX))
        small = np.asarray(Image.fromarray(mask.astype(np.uint8) * 255).resize(size, Image.Resampling.NEAREST)) > 127
        tile = rgb.astype(np.float32)
        tile[~small] = 0.35 * tile[~small] + 0.65 * np.array([20, 40, 120])
        edge = small & ~morphology.erosion(small, morphology.disk(1))
        tile[edge] = (255, 0, 255)
        tiles.append(tile.astype(np.uint8))
    if not tiles:
        return Image.new("RGB", (thumb, thumb))
    height = max(t.shape[0] for t in tiles)
    width = max(t.shape[1] for t in tiles)
    rows = (len(tiles) + columns - 1) // columns
    sheet = np.full((rows * (height + 4), min(columns, len(tiles)) * (width + 4), 3), 255, dtype=np.uint8)
    for index, tile in enumerate(tiles):
        row, column = divmod(index, columns)
        y, x = row * (height + 4), column * (width + 4)
        sheet[y : y + tile.shape[0], x : x + tile.shape[1]] = tile
    return Image.fromarray(sheet)
