"""Helpers shared by the LPIPS tests: random weights, torchmetrics' LPIPS built offline, test images."""

from __future__ import annotations

import torch
import torchvision

from tomato_nerf.metrics import lpips_weights
from tomato_nerf.metrics.lpips import _alexnet_features


def random_state_dict(seed: int = 0) -> dict:
    """A randomly initialised AlexNet backbone with positive random heads (same layout)."""
    gen = torch.Generator().manual_seed(seed)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        state = {f"features.{k}": v.clone() for k, v in _alexnet_features().state_dict().items()}
    for k, c in enumerate(lpips_weights.LPIPS_ALEX_CHANNELS):
        state[f"lins.{k}.weight"] = torch.rand(1, c, 1, 1, generator=gen) * 0.1
    return state


def torchmetrics_lpips_with(state: dict, monkeypatch):
    """torchmetrics' LPIPS-alex (normalize=True, as nerfstudio builds it), built offline: torchvision's
    ``alexnet`` builder is replaced by one that loads ``state``'s backbone instead of downloading; the
    heads are the ones in ``state`` (loaded into the metric's ``lin{k}``)."""
    from torchmetrics.image.lpip import LearnedPerceptualImagePatchSimilarity

    original_alexnet = torchvision.models.alexnet

    def offline_alexnet(*, weights=None, **kwargs):
        model = original_alexnet(weights=None, **kwargs)
        if weights is not None:
            backbone = {k[len("features."):]: v for k, v in state.items() if k.startswith("features.")}
            model.features.load_state_dict(backbone, strict=True)
        return model

    monkeypatch.setattr(torchvision.models, "alexnet", offline_alexnet)
    metric = LearnedPerceptualImagePatchSimilarity(net_type="alex", normalize=True)
    for k in range(len(lpips_weights.LPIPS_ALEX_CHANNELS)):
        metric.net.lins[k].model[-1].weight.data.copy_(state[f"lins.{k}.weight"])
    assert torch.equal(metric.net.net.slice1[0].weight, state["features.0.weight"])
    assert torch.equal(metric.net.net.slice5[0].bias, state["features.10.bias"])
    return metric


def smooth_images(batch: int, height: int, width: int, seed: int) -> torch.Tensor:
    """Random smooth images in [0, 1] (low-res noise upsampled), [B, 3, H, W]."""
    gen = torch.Generator().manual_seed(seed)
    low = torch.rand(batch, 3, max(2, height // 8), max(2, width // 8), generator=gen)
    return torch.nn.functional.interpolate(low, size=(height, width), mode="bicubic", align_corners=False).clamp(0, 1)
