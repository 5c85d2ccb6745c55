"""Running nerfstudio's own nerfacto offline, for comparison runs only (nerfstudio itself is not patched).

nerfacto builds torchmetrics' LPIPS in ``populate_modules``, which downloads AlexNet weights: offline it
crashes at start-up. :func:`offline_lpips_for_nerfstudio` swaps torchmetrics' class, in this process only,
for one backed by our offline LPIPS (same network, same weights as our models use).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


class _OfflineTorchmetricsLPIPS(nn.Module):
    """Stands in for torchmetrics' LearnedPerceptualImagePatchSimilarity(normalize=True): images in [0, 1]."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__()

    def forward(self, img1: Tensor, img2: Tensor) -> Tensor:
        from tomato_nerf.metrics import get_lpips

        lpips = get_lpips()
        if lpips is None:
            return torch.tensor(float("nan"))
        return lpips(img1, img2)


def offline_lpips_for_nerfstudio() -> None:
    """Make nerfstudio's models build an offline LPIPS (call before setting up their pipeline)."""
    import torchmetrics.image.lpip as lpip_module

    lpip_module.LearnedPerceptualImagePatchSimilarity = _OfflineTorchmetricsLPIPS  # type: ignore[misc]
