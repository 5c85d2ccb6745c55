"""PSNR / SSIM / LPIPS of a rendered image against the ground truth, as nerfstudio's models report them.

PSNR and SSIM are torchmetrics' (``data_range=1.0``, as nerfstudio's ``PeakSignalNoiseRatio`` /
``structural_similarity_index_measure``); LPIPS is :func:`~tomato_nerf.metrics.lpips.get_lpips`
and its key is absent when no local weights exist, or when the image is smaller than AlexNet's
receptive field allows (LPIPS_MIN_SIZE; e.g. the 1/8 scale of a 64 px test image) -- never a fake 0.
SSIM likewise needs its 11 px window.
"""

from __future__ import annotations

import torch
from jaxtyping import Float
from torch import Tensor
from torchmetrics.functional.image import peak_signal_noise_ratio, structural_similarity_index_measure

from tomato_nerf.metrics.lpips import get_lpips

LPIPS_MIN_SIZE = 32
"""AlexNet's strided conv + two max-pools leave no pixels for images below ~32 px on a side."""
SSIM_MIN_SIZE = 11
"""torchmetrics' SSIM uses an 11 x 11 Gaussian window."""
PSNR_CAP = 100.0
"""PSNR of a perfect prediction (MSE 0, e.g. an all-black test image) is +inf; capped at -10 log10(1e-10),
as the models' training PSNR is, so a mean over test images stays finite."""


@torch.no_grad()
def image_metrics(pred: Float[Tensor, "B 3 H W"], gt: Float[Tensor, "B 3 H W"]) -> dict[str, float]:
    """``{"psnr", "ssim"[, "lpips"]}`` as floats, averaged over the batch; images in [0, 1]."""
    if pred.ndim != 4 or pred.shape[1] != 3 or pred.shape != gt.shape:
        raise ValueError(f"image_metrics expects two [B, 3, H, W] images of one shape, got "
                         f"{tuple(pred.shape)} and {tuple(gt.shape)}")
    pred, gt = pred.float(), gt.float()
    metrics = {"psnr": min(float(peak_signal_noise_ratio(pred, gt, data_range=1.0)), PSNR_CAP)}
    if min(pred.shape[-2:]) >= SSIM_MIN_SIZE:
        metrics["ssim"] = float(structural_similarity_index_measure(pred, gt, data_range=1.0))
    lpips = get_lpips() if min(pred.shape[-2:]) >= LPIPS_MIN_SIZE else None
    if lpips is not None:
        metrics["lpips"] = float(lpips(pred, gt))
    return metrics
