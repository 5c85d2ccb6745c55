"""Tomato-NeRF's pipeline: nerfstudio's VanillaPipeline with Mip-NeRF-style multiscale evaluation.

Each eval image is scored at every scale s of the data manager: the ground truth is area-downscaled by s,
the camera rescaled by 1/s (intrinsics / s), the model renders that camera and its own
``get_image_metrics_and_images`` scores it. The result holds per-scale means (``psnr_1x``, ``psnr_2x``, ...)
and, under the plain names (``psnr``, ``ssim``, ``lpips``, ...), the mean over scales (Mip-NeRF's
"average over the four scales").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from time import time
from typing import Dict, List, Optional, Sequence, Type

import torch
import torchvision.utils as vutils

from nerfstudio.data.datamanagers.base_datamanager import DataManagerConfig
from nerfstudio.models.base_model import ModelConfig
from nerfstudio.pipelines.base_pipeline import VanillaPipeline, VanillaPipelineConfig
from nerfstudio.utils import profiler

from tomato_nerf.data.multiscale import area_downscale, downscale_mask, scaled_cameras
from tomato_nerf.data.multiscale_datamanager import TomatoDataManager, TomatoDataManagerConfig
from tomato_nerf.progress import progress_bar


@dataclass
class TomatoPipelineConfig(VanillaPipelineConfig):
    """VanillaPipeline + multiscale evaluation over the data manager's scales."""

    _target: Type = field(default_factory=lambda: TomatoPipeline)
    datamanager: DataManagerConfig = field(default_factory=TomatoDataManagerConfig)
    """specifies the datamanager config"""
    model: ModelConfig = field(default_factory=ModelConfig)
    """specifies the model config"""


def scale_suffix(scale: int) -> str:
    """Key suffix of a scale: 1 -> "_1x"."""
    return f"_{scale}x"


def aggregate_multiscale_metrics(
    per_image: Sequence[Dict[str, float]], scales: Sequence[int], get_std: bool = False
) -> Dict[str, float]:
    """Means over images of per-scale metrics, plus each metric's mean over scales under its plain name.

    Args:
        per_image: one dict per image with keys ``{metric}_{s}x`` for every s in ``scales``.
    Returns:
        ``{metric}_{s}x`` (mean over the images that have it) and ``{metric}`` (mean over images of the mean
        over the scales where the metric is defined: LPIPS needs >= 32 px, so a small scene's 1/8 scale has
        none), with ``{metric}_num_scales`` saying how many scales that mean covers when it is not all of
        them, and ``_std`` (over images) when ``get_std``.
    """
    keys = list(dict.fromkeys(key for values in per_image for key in values))
    first_suffix = scale_suffix(scales[0])
    names = [key[: -len(first_suffix)] for key in keys if key.endswith(first_suffix)]
    rows: List[Dict[str, float]] = []
    for values in per_image:
        row = dict(values)
        for name in names:
            present = [values[f"{name}{scale_suffix(scale)}"] for scale in scales if f"{name}{scale_suffix(scale)}" in values]
            if present:
                row[name] = sum(present) / len(present)
                if len(present) < len(scales):
                    row[f"{name}_num_scales"] = float(len(present))
        rows.append(row)
    result: Dict[str, float] = {}
    for key in list(dict.fromkeys(key for row in rows for key in row)):
        column = torch.tensor([row[key] for row in rows if key in row], dtype=torch.float64)
        if get_std:
            std, mean = torch.std_mean(column)
            result[key] = float(mean)
            result[f"{key}_std"] = float(std)
        else:
            result[key] = float(column.mean())
    return result


class TomatoPipeline(VanillaPipeline):
    """See the module docstring; training is VanillaPipeline's."""

    config: TomatoPipelineConfig
    datamanager: TomatoDataManager

    @staticmethod
    def _scaled_batch(batch: Dict, scale: int) -> Dict:
        """GT image (area filter) and mask (majority vote) at ``scale``; mask as float {0, 1} [H, W, 1]."""
        out = {"image": area_downscale(batch["image"], scale), "image_idx": batch["image_idx"]}
        if "mask" in batch:
            mask = batch["mask"][..., 0].bool().to(out["image"].device)
            out["mask"] = downscale_mask(mask, scale).float().unsqueeze(-1)
        return out

    @profiler.time_function
    def get_average_eval_image_metrics(
        self, step: Optional[int] = None, output_path: Optional[Path] = None, get_std: bool = False
    ):
        """Average metrics over the eval images at every scale of the data manager.

        Returns ``{metric}_{s}x`` per scale, ``{metric}`` = mean over scales, and ``_std`` over images when
        ``get_std``. With one scale (multiscale off) only nerfstudio's plain keys, at full resolution; the
        model's batch holds ``image``, ``image_idx`` and (when the scene has masks, from files or alpha)
        ``mask`` either way. Rendered images go to ``output_path`` as ``eval_{key}_{idx:04d}.png`` at 1x and
        ``eval_{key}_{idx:04d}_{s}x.png`` at the other scales.
        """
        scales = self.datamanager.scales
        data_loader = self.datamanager.fixed_indices_eval_dataloader
        self.eval()
        if output_path is not None:
            output_path.mkdir(exist_ok=True, parents=True)
        per_image: List[Dict[str, float]] = []
        with progress_bar() as progress:
            task = progress.add_task(
                f"[green]Evaluating all images at scales {list(scales)}...", total=len(data_loader) * len(scales)
            )
            for idx, (camera, batch) in enumerate(data_loader):
                row: Dict[str, float] = {}
                for scale in scales:
                    start = time()
                    scaled_camera = scaled_cameras(camera, scale)
                    scaled_batch = self._scaled_batch(batch, scale)
                    outputs = self.model.get_outputs_for_camera(camera=scaled_camera)
                    metrics, images = self.model.get_image_metrics_and_images(outputs, scaled_batch)
                    num_rays = int(scaled_camera.height.item() * scaled_camera.width.item())
                    assert "num_rays_per_sec" not in metrics and "fps" not in metrics
                    metrics["num_rays_per_sec"] = num_rays / max(time() - start, 1e-9)
                    metrics["fps"] = metrics["num_rays_per_sec"] / num_rays
                    for key, value in metrics.items():
                        row[f"{key}{scale_suffix(scale)}"] = float(value)
                    if output_path is not None:
                        suffix = "" if scale == 1 else scale_suffix(scale)
                        for key, image in images.items():
                            vutils.save_image(
                                image.permute(2, 0, 1).cpu(), output_path / f"eval_{key}_{idx:04d}{suffix}.png"
                            )
                    progress.advance(task)
                per_image.append(row)
        self.train()
        if not per_image:
            raise ValueError("no eval images to evaluate")
        metrics = aggregate_multiscale_metrics(per_image, scales, get_std=get_std)
        if scales == (1,):  # single scale: nerfstudio's plain keys only
            metrics = {key: value for key, value in metrics.items() if scale_suffix(1) not in key}
        return metrics
