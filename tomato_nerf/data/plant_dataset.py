"""nerfstudio's InputDataset, plus the plant mask an RGBA image carries in its alpha channel.

A scene's plant mask is the ``mask_path`` file of a frame when transforms.json has one (nerfstudio's
``get_data`` loads it), else the alpha channel of an RGBA image (alpha > 0.5), else there is none. Every
consumer (the pixel pool, the visual hull, the eval dataloaders) reads images and masks through
:meth:`PlantDataset.get_data`, so they all agree on what the mask is.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Dict, Iterator, Literal, Optional, Tuple, TypeVar

import torch
from jaxtyping import Bool, UInt8
from torch import Tensor

from nerfstudio.data.datasets.base_dataset import InputDataset

View = Tuple[UInt8[Tensor, "h w c"], Optional[Bool[Tensor, "h w"]]]
T = TypeVar("T")


class PlantDataset(InputDataset):
    """InputDataset whose ``get_data`` also gives ``mask`` [H, W, 1] (bool) from an RGBA image's alpha channel
    when the scene has no mask files. An RGBA image stays RGBA (straight alpha) unless the dataparser sets an
    ``alpha_color``, in which case nerfstudio composites it and there is no alpha left to read."""

    @property
    def has_mask_files(self) -> bool:
        """True when transforms.json gives a ``mask_path`` per frame."""
        return self._dataparser_outputs.mask_filenames is not None

    @property
    def dataparser_scale(self) -> float:
        """The dataparser's scale s: distances in the dataset's frame are s times those of transforms.json."""
        return float(self._dataparser_outputs.dataparser_scale)

    def get_data(self, image_idx: int, image_type: Literal["uint8", "float32"] = "float32") -> Dict:
        data = super().get_data(image_idx, image_type=image_type)
        image = data["image"]
        if "mask" not in data and image.shape[-1] == 4:
            half = 127 if image.dtype == torch.uint8 else 0.5  # alpha > 0.5 of full opacity
            data["mask"] = image[..., 3:] > half
        return data

    def view(self, index: int) -> View:
        """(uint8 image, bool mask [H, W] or None) of one image at the dataset's resolution."""
        data = self.get_data(index, image_type="uint8")
        mask = data.get("mask")
        return data["image"], (mask[..., 0].bool() if mask is not None else None)

    def views(self, on_each: Optional[Callable[[], None]] = None) -> Iterator[View]:
        """Every :meth:`view` in order, decoded on a few threads (PIL releases the GIL); ``on_each`` after each."""
        for view in ordered_parallel(self.view, len(self)):
            yield view
            if on_each is not None:
                on_each()


def ordered_parallel(function: Callable[[int], T], count: int, workers: int = 4, window: int = 16) -> Iterator[T]:
    """``function(0..count-1)`` on a thread pool, yielded in order, at most ``window`` results held at once."""
    with ThreadPoolExecutor(max_workers=workers) as executor:
        for start in range(0, count, window):
            yield from executor.map(function, range(start, min(start + window, count)))
