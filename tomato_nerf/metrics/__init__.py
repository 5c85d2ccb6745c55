"""Image metrics as nerfstudio reports them (PSNR, SSIM, torchmetrics' LPIPS from local weights).

Names are imported lazily so ``python -m tomato_nerf.metrics.fetch_weights`` does not pay for torchmetrics.
"""

from importlib import import_module
from typing import Any

_EXPORTS = {
    "image_metrics": "tomato_nerf.metrics.image_quality",
    "lpips_metric": "tomato_nerf.metrics.image_quality",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
