"""PSNR / SSIM / LPIPS of a rendered image against the ground truth, as nerfstudio's models report them.

All three are torchmetrics': PSNR and SSIM with ``data_range=1.0`` (nerfstudio's
``PeakSignalNoiseRatio`` / ``structural_similarity_index_measure``), LPIPS the very class nerfacto builds,
``LearnedPerceptualImagePatchSimilarity(net_type="alex", normalize=True)``, whose AlexNet backbone
torchvision reads from the project's own cache folder (put there by ``python -m tomato_nerf.metrics.fetch_weights``;
torch hub points there only while the metric is built; nothing is downloaded). The ``lpips`` key is absent when
the image is smaller than AlexNet's receptive field allows (LPIPS_MIN_SIZE; e.g. the 1/8 scale of a 64 px test
image) -- never a fake 0. SSIM likewise needs its 11 px window.

:func:`region_metrics` scores the plant and the background apart (a near background can be most of an image:
a full-image number then says little about the plant): PSNR over the region's pixels, SSIM as the mean of
torchmetrics' SSIM map over them, LPIPS of the prediction with everything outside the region replaced by the
ground truth (so only the region's errors count).
"""

from __future__ import annotations

import functools
import math
from typing import Optional

import torch
from jaxtyping import Bool, Float
from torch import Tensor
from torchmetrics.functional.image import peak_signal_noise_ratio, structural_similarity_index_measure
from torchmetrics.image.lpip import LearnedPerceptualImagePatchSimilarity

from tomato_nerf.metrics.fetch_weights import alexnet_weights_file, own_hub_dir

LPIPS_MIN_SIZE = 32
"""AlexNet's strided conv + two max-pools leave no pixels for images below ~32 px on a side."""
SSIM_MIN_SIZE = 11
"""torchmetrics' SSIM uses an 11 x 11 Gaussian window."""
PSNR_CAP = 100.0
"""PSNR of a perfect prediction (MSE 0, e.g. an all-black test image) is +inf; capped at -10 log10(1e-10),
as the models' training PSNR is, so a mean over test images stays finite."""


@functools.lru_cache(maxsize=1)
def lpips_metric() -> LearnedPerceptualImagePatchSimilarity:
    """The process-wide LPIPS-alex metric, built on first use (a failed build is not cached).

    torchvision reads the AlexNet backbone while torch hub points at our folder (:func:`own_hub_dir`: for this
    call only, the process's own setting is put back). Raises ``FileNotFoundError`` when the weights are not
    there, instead of letting torchvision try to download them, and ``RuntimeError`` naming the fix when the
    file does not load.
    """
    with own_hub_dir() as hub:
        path = alexnet_weights_file(hub)
        if not path.is_file():
            raise FileNotFoundError(f"LPIPS: no AlexNet weights at {path}; run `make install` "
                                    "(it runs python -m tomato_nerf.metrics.fetch_weights)")
        try:
            return LearnedPerceptualImagePatchSimilarity(net_type="alex", normalize=True).eval()
        except Exception as exc:  # truncated, not a checkpoint, wrong keys
            raise RuntimeError(f"LPIPS: the AlexNet weights at {path} do not load ({type(exc).__name__}); "
                               "run `make install` (it rebuilds them)") from exc


REGIONS = ("plant", "background")
"""Suffixes of the region metrics: ``psnr_plant``, ``ssim_background``, ..."""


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
    if min(pred.shape[-2:]) >= LPIPS_MIN_SIZE:
        lpips = lpips_metric().to(pred.device)
        try:
            metrics["lpips"] = float(lpips(pred, gt))
        finally:
            lpips.reset()  # the metric keeps every batch's scores otherwise
    return metrics


@torch.no_grad()
def region_metrics(
    pred: Float[Tensor, "B 3 H W"], gt: Float[Tensor, "B 3 H W"], plant: Bool[Tensor, "B 1 H W"]
) -> dict[str, float]:
    """``{metric}_plant`` and ``{metric}_background`` (see the module docstring); a region with no pixel has none.

    PSNR_region = -10 log10(sum_region (pred - gt)^2 / (3 |region|)), capped at :data:`PSNR_CAP`.
    """
    pred, gt = pred.float(), gt.float()
    metrics: dict[str, float] = {}
    ssim_map = None
    if min(pred.shape[-2:]) >= SSIM_MIN_SIZE:
        _, ssim_map = structural_similarity_index_measure(pred, gt, data_range=1.0, return_full_image=True)
    for name, region in zip(REGIONS, (plant, ~plant)):
        count = int(region.sum())
        if count == 0:
            continue
        weight = region.expand_as(pred).float()
        mse = float(((pred - gt) ** 2 * weight).sum()) / (3 * count)
        metrics[f"psnr_{name}"] = PSNR_CAP if mse <= 10 ** (-PSNR_CAP / 10) else -10.0 * math.log10(mse)
        if ssim_map is not None:
            metrics[f"ssim_{name}"] = float((ssim_map * weight).sum()) / (3 * count)
        if min(pred.shape[-2:]) >= LPIPS_MIN_SIZE:
            only_region = torch.where(region.expand_as(pred), pred, gt)
            lpips = lpips_metric().to(pred.device)
            try:
                metrics[f"lpips_{name}"] = float(lpips(only_region.clamp(0.0, 1.0), gt))
            finally:
                lpips.reset()
    return metrics


def view_metrics(
    rgb: Float[Tensor, "H W 3"], gt: Float[Tensor, "H W 3"], plant: Optional[Bool[Tensor, "H W 1"]] = None
) -> dict[str, float]:
    """One rendered view against its ground truth (HWC, 0..1): :func:`image_metrics`, plus :func:`region_metrics`
    when the view has a plant mask."""
    to_bchw = lambda image: torch.moveaxis(image, -1, 0)[None]  # noqa: E731
    pred, target = to_bchw(rgb).clamp(0.0, 1.0), to_bchw(gt).clamp(0.0, 1.0)
    metrics = image_metrics(pred, target)
    if plant is not None:
        metrics.update(region_metrics(pred, target, to_bchw(plant.to(rgb.device)).bool()))
    return metrics
