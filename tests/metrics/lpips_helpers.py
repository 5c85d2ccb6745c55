"""Test images for the LPIPS tests: an analytic pair (reproducible anywhere) and smooth random images."""

from __future__ import annotations

import math

import torch


def reference_pair() -> tuple[torch.Tensor, torch.Tensor]:
    """Two analytic ``[2, 3, 64, 96]`` images in [0.1, 0.9]: image 0 against an unrelated pattern,
    image 1 against a copy with its phase shifted by 0.1 rad (a small difference)."""
    yy, xx = torch.meshgrid(torch.linspace(0.0, 1.0, 64, dtype=torch.float64),
                            torch.linspace(0.0, 1.5, 96, dtype=torch.float64), indexing="ij")
    tau = 2.0 * math.pi

    def pattern(fx: float, fy: float, phase: float) -> torch.Tensor:
        return torch.stack([0.5 + 0.4 * torch.sin(tau * (fx * xx + fy * yy) + phase),
                            0.5 + 0.4 * torch.cos(tau * fy * yy - phase),
                            0.5 + 0.3 * torch.sin(tau * fx * xx * yy + 2.0 * phase)])

    pred = torch.stack([pattern(3.0, 1.0, 0.0), pattern(2.0, 3.0, 0.5)])
    target = torch.stack([pattern(1.0, 4.0, 1.0), pattern(2.0, 3.0, 0.6)])
    return pred.float(), target.float()


def smooth_images(batch: int, height: int, width: int, seed: int) -> torch.Tensor:
    """Random smooth images in [0, 1] (low-res noise upsampled), [B, 3, H, W]."""
    gen = torch.Generator().manual_seed(seed)
    low = torch.rand(batch, 3, max(2, height // 8), max(2, width // 8), generator=gen)
    return torch.nn.functional.interpolate(low, size=(height, width), mode="bicubic", align_corners=False).clamp(0, 1)
