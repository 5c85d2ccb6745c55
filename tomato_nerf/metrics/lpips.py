"""LPIPS (AlexNet variant, as nerfstudio's models report it) that never touches the network.

LPIPS (Zhang et al. 2018), as in torchmetrics' ``LearnedPerceptualImagePatchSimilarity(net_type="alex",
normalize=True)``: images in [0, 1] are mapped to [-1, 1], scaled per channel
``(x - shift) / scale``; for the five AlexNet relu taps l, features are unit-normalised over channels
``f / sqrt(eps + sum_c f^2)``, and

    LPIPS(x, y) = sum_l mean_{h,w} sum_c w_{l,c} (f_l(x) - f_l(y))^2_{c,h,w}

with the learned non-negative head weights w_l. The score is averaged over the batch.

:func:`get_lpips` builds the network on first use from local weights only
(:func:`~tomato_nerf.metrics.lpips_weights.find_lpips_state_dict`) and returns None, after one
warning, when there are none.
"""

from __future__ import annotations

import threading
import warnings
from typing import Literal, Mapping, Optional

import torch
from jaxtyping import Float
from torch import Tensor, nn

from tomato_nerf.metrics.lpips_weights import (
    ALEXNET_CONV_INDICES,
    EXPECTED_SHAPES,
    LPIPS_ALEX_CHANNELS,
    check_state_dict,
    find_lpips_state_dict,
)

LPIPS_SHIFT = (-0.030, -0.088, -0.188)
LPIPS_SCALE = (0.458, 0.448, 0.450)
NORMALIZE_EPS = 1e-8
"""As torchmetrics (``lpips`` 0.1.4 uses ``f / (||f|| + 1e-10)``; the difference is below 1e-6)."""
RELU_TAPS = (1, 4, 7, 9, 11)
"""Indices in ``alexnet().features`` whose outputs LPIPS compares."""


class LPIPSUnavailableWarning(UserWarning):
    """No local AlexNet weights: LPIPS is reported as missing."""


def _alexnet_features() -> nn.Sequential:
    """torchvision's ``alexnet().features[:12]`` (same module indices, so its state dict loads)."""
    convs = {
        0: nn.Conv2d(3, 64, kernel_size=11, stride=4, padding=2),
        3: nn.Conv2d(64, 192, kernel_size=5, padding=2),
        6: nn.Conv2d(192, 384, kernel_size=3, padding=1),
        8: nn.Conv2d(384, 256, kernel_size=3, padding=1),
        10: nn.Conv2d(256, 256, kernel_size=3, padding=1),
    }
    layers: list[nn.Module] = []
    for i in range(RELU_TAPS[-1] + 1):
        if i in convs:
            layers.append(convs[i])
        elif i in (2, 5):
            layers.append(nn.MaxPool2d(kernel_size=3, stride=2))
        else:
            layers.append(nn.ReLU(inplace=False))
    assert tuple(sorted(convs)) == ALEXNET_CONV_INDICES
    return nn.Sequential(*layers)


class OfflineLPIPS(nn.Module):
    """LPIPS-alex from an explicit state dict (layout: :mod:`tomato_nerf.metrics.lpips_weights`).

    Call as ``lpips(pred, target)`` on ``[B, 3, H, W]`` images in [0, 1]; returns the batch mean
    (``reduction="none"``: one value per image). The module follows the images' device.
    """

    def __init__(self, state_dict: Mapping[str, Tensor]):
        super().__init__()
        self.features = _alexnet_features()
        self.lins = nn.ModuleList(nn.Conv2d(c, 1, kernel_size=1, bias=False) for c in LPIPS_ALEX_CHANNELS)
        self.load_state_dict(check_state_dict(state_dict, tuple(EXPECTED_SHAPES)), strict=True)
        self.register_buffer("shift", torch.tensor(LPIPS_SHIFT).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("scale", torch.tensor(LPIPS_SCALE).view(1, 3, 1, 1), persistent=False)
        self.requires_grad_(False)
        self.eval()

    def _taps(self, x: Float[Tensor, "B 3 H W"]) -> list[Tensor]:
        taps = []
        for i, layer in enumerate(self.features):
            x = layer(x)
            if i in RELU_TAPS:
                taps.append(x)
        return taps

    def forward(
        self,
        pred: Float[Tensor, "B 3 H W"],
        target: Float[Tensor, "B 3 H W"],
        reduction: Literal["mean", "none"] = "mean",
    ) -> Tensor:
        if pred.ndim != 4 or pred.shape[1] != 3 or pred.shape != target.shape:
            raise ValueError(f"LPIPS expects two [B, 3, H, W] images of one shape, got "
                             f"{tuple(pred.shape)} and {tuple(target.shape)}")
        if self.shift.device != pred.device:
            self.to(pred.device)
        batch = pred.shape[0]
        both = torch.cat([pred, target]).to(torch.float32) * 2.0 - 1.0  # [0, 1] -> [-1, 1]
        both = (both - self.shift) / self.scale
        score = torch.zeros(batch, device=pred.device)
        for lin, feat in zip(self.lins, self._taps(both)):
            feat = feat / torch.sqrt(NORMALIZE_EPS + feat.pow(2).sum(dim=1, keepdim=True))
            score = score + lin((feat[:batch] - feat[batch:]).pow(2)).mean(dim=(1, 2, 3))
        if reduction == "none":
            return score
        if reduction == "mean":
            return score.mean()
        raise ValueError(f"unknown reduction {reduction!r}")


class _LazyLPIPS:
    """Process-wide LPIPS instance, built on first request; warns once when unavailable."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._model: Optional[OfflineLPIPS] = None
        self.source: Optional[str] = None
        self._warned = False

    def get(self) -> Optional[OfflineLPIPS]:
        with self._lock:
            if self._model is None:
                state, where = find_lpips_state_dict()
                if state is not None:
                    self._model, self.source = OfflineLPIPS(state), where
                elif not self._warned:
                    self._warned = True
                    warnings.warn(
                        f"LPIPS unavailable: no local AlexNet weights ({where}); the lpips metric is "
                        "left out. Fetch them with: python -m tomato_nerf.metrics.fetch_weights",
                        LPIPSUnavailableWarning,
                        stacklevel=3,
                    )
            return self._model

    def reset(self) -> None:
        """Forget the instance and the warning (tests, or after fetching the weights)."""
        with self._lock:
            self._model, self.source, self._warned = None, None, False


_LAZY = _LazyLPIPS()


def get_lpips() -> Optional[OfflineLPIPS]:
    """The shared LPIPS-alex callable ``(pred, target) -> Tensor``, or None when no weights are on
    disk (warned once per process). Nothing is downloaded."""
    return _LAZY.get()


def lpips_source() -> Optional[str]:
    """Which file the shared instance was built from (None before first use / when unavailable)."""
    return _LAZY.source


def reset_lpips() -> None:
    """Drop the shared instance and re-arm the one-time warning."""
    _LAZY.reset()
