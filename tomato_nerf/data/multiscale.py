"""Mip-NeRF-style image pyramids: area-filtered images, majority-vote masks, and the matching cameras.

Scale ``s`` keeps the top-left ``(H // s) * s`` x ``(W // s) * s`` pixels and averages each s x s block,
so low-res pixel (i, j) covers exactly full-res pixels [i s, (i + 1) s) x [j s, (j + 1) s): its centre
maps to ``(i + 0.5) s`` and the pinhole intrinsics become fx / s, fy / s, cx / s, cy / s
(``Cameras.rescale_output_resolution(1 / s)``).
"""

from __future__ import annotations

from copy import deepcopy
from typing import Sequence

import torch
import torch.nn.functional as F
from jaxtyping import Bool, Shaped
from torch import Tensor

from nerfstudio.cameras.cameras import Cameras


def area_downscale(image: Shaped[Tensor, "h w c"], scale: int) -> Shaped[Tensor, "h2 w2 c"]:
    """Average ``scale x scale`` blocks (box / area filter); keeps the dtype (uint8 is rounded back).

    A 4-channel image is treated as straight-alpha RGBA and averaged premultiplied, so that compositing the
    result on any background equals the average of the composited full-res pixels.
    """
    if scale == 1:
        return image
    height, width, channels = image.shape
    out_h, out_w = height // scale, width // scale
    is_uint8 = image.dtype == torch.uint8
    values = image[: out_h * scale, : out_w * scale].float()
    if is_uint8:
        values = values / 255.0
    if channels == 4:
        values = torch.cat([values[..., :3] * values[..., 3:], values[..., 3:]], dim=-1)
    pooled = F.avg_pool2d(values.permute(2, 0, 1)[None], kernel_size=scale, stride=scale)[0].permute(1, 2, 0)
    if channels == 4:
        alpha = pooled[..., 3:]
        rgb = torch.where(alpha > 1e-6, pooled[..., :3] / alpha.clamp_min(1e-6), torch.zeros_like(pooled[..., :3]))
        pooled = torch.cat([rgb.clamp(0.0, 1.0), alpha], dim=-1)
    if is_uint8:
        return (pooled * 255.0 + 0.5).clamp(0, 255).to(torch.uint8)
    return pooled.to(image.dtype)


def downscale_mask(mask: Bool[Tensor, "h w"], scale: int) -> Bool[Tensor, "h2 w2"]:
    """Majority vote over each ``scale x scale`` block (ties count as foreground, so thin stems survive)."""
    if scale == 1:
        return mask.bool()
    height, width = mask.shape
    out_h, out_w = height // scale, width // scale
    block = mask[: out_h * scale, : out_w * scale].float()[None, None]
    return F.avg_pool2d(block, kernel_size=scale, stride=scale)[0, 0] >= 0.5


def max_downscale_mask(mask: Bool[Tensor, "h w"], scale: int) -> Bool[Tensor, "h2 w2"]:
    """A block is foreground when any of its pixels is (conservative: the silhouette only grows).

    Covers the whole image (partial blocks at the border are kept), so it pairs with intrinsics / scale.
    """
    if scale == 1:
        return mask.bool()
    return F.max_pool2d(mask.float()[None, None], kernel_size=scale, stride=scale, ceil_mode=True)[0, 0] > 0.5


def scaled_cameras(cameras: Cameras, scale: int) -> Cameras:
    """A copy of ``cameras`` for images downscaled by ``scale``: intrinsics / scale, size floor(size / scale)."""
    out = deepcopy(cameras)
    if scale == 1:
        return out
    width, height = cameras.width.clone(), cameras.height.clone()
    out.rescale_output_resolution(1.0 / scale)
    # rescale_output_resolution multiplies in float32; integer division matches area_downscale exactly.
    out.width = torch.div(width, scale, rounding_mode="floor")
    out.height = torch.div(height, scale, rounding_mode="floor")
    return out


def concat_cameras(cameras: Sequence[Cameras]) -> Cameras:
    """Concatenate 1-D batches of cameras (sizes may differ) into one ``Cameras`` object."""

    def cat(name: str):
        values = [getattr(camera, name) for camera in cameras]
        return None if values[0] is None else torch.cat(values, dim=0)

    metadata = None
    if cameras[0].metadata:
        metadata = {}
        for key, value in cameras[0].metadata.items():
            if isinstance(value, Tensor):
                metadata[key] = torch.cat([camera.metadata[key] for camera in cameras], dim=0)
            else:
                metadata[key] = value
    return Cameras(
        camera_to_worlds=cat("camera_to_worlds"),
        fx=cat("fx"),
        fy=cat("fy"),
        cx=cat("cx"),
        cy=cat("cy"),
        width=cat("width"),
        height=cat("height"),
        distortion_params=cat("distortion_params"),
        camera_type=cat("camera_type"),
        times=cat("times"),
        metadata=metadata,
    )


def multiscale_cameras(cameras: Cameras, scales: Sequence[int]) -> Cameras:
    """The cameras at every scale, scale-major: index ``k * len(cameras) + i`` is camera i at ``scales[k]``."""
    return concat_cameras([scaled_cameras(cameras, scale) for scale in scales])

