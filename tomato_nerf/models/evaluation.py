"""Per-image evaluation shared by our models: PSNR / SSIM / LPIPS (offline) and the images to log."""

from __future__ import annotations

from typing import Dict, Tuple

import torch
from torch import Tensor

from nerfstudio.model_components.renderers import RGBRenderer
from nerfstudio.utils import colormaps


def rgb_eval_metrics_and_images(
    renderer_rgb: RGBRenderer, outputs: Dict[str, Tensor], batch: Dict[str, Tensor]
) -> Tuple[Dict[str, float], Dict[str, Tensor]]:
    """Metrics of a rendered test image against its ground truth, and side-by-side images.

    The ground truth is blended with the renderer's background (black for "random", as nerfstudio does)
    so an RGBA scene is compared on the same background the prediction was composited on. With a plant
    mask in the batch (mask files, or an RGBA image's alpha), the plant and the background are also scored
    apart (``psnr_plant``, ``psnr_background``, ...; :func:`~tomato_nerf.metrics.image_quality.region_metrics`).
    """
    from tomato_nerf.metrics.image_quality import view_metrics  # torchmetrics: evaluation only

    rgb = outputs["rgb"]
    gt = renderer_rgb.blend_background(batch["image"].to(rgb.device))
    metrics = view_metrics(rgb, gt, batch.get("mask"))
    accumulation = colormaps.apply_colormap(outputs["accumulation"])
    depth = colormaps.apply_depth_colormap(outputs["depth"], accumulation=outputs["accumulation"])
    images = {"img": torch.cat([gt, rgb], dim=1), "accumulation": accumulation, "depth": depth}
    return metrics, images
