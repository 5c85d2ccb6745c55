"""TomatoPipeline: multiscale evaluation (per-scale metrics and their mean), with a stand-in model."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Dict, Type

import numpy as np
import pytest
import torch
from PIL import Image

from nerfstudio.cameras.cameras import Cameras, CameraType
from nerfstudio.data.dataparsers.nerfstudio_dataparser import NerfstudioDataParserConfig
from nerfstudio.models.base_model import Model, ModelConfig
from tomato_nerf.data.multiscale_datamanager import TomatoDataManagerConfig
from tomato_nerf.pipelines.tomato_pipeline import TomatoPipelineConfig, aggregate_multiscale_metrics

SCALES = (1, 2, 4, 8)


def direction_colour(directions: torch.Tensor) -> torch.Tensor:
    return 0.5 + 0.5 * directions


def psnr_on_white(rgb: torch.Tensor, gt: torch.Tensor) -> float:
    if gt.shape[-1] == 4:
        gt = gt[..., :3] * gt[..., 3:] + (1.0 - gt[..., 3:])
    return float(-10.0 * torch.log10(torch.mean((rgb - gt) ** 2)))


@dataclass
class DirectionColourModelConfig(ModelConfig):
    _target: Type = field(default_factory=lambda: DirectionColourModel)


class DirectionColourModel(Model):
    """Renders colour = 0.5 + 0.5 * ray direction: a deterministic, resolution-dependent 'prediction'."""

    def populate_modules(self):
        self.collider = None

    def get_param_groups(self):
        return {}

    def get_outputs(self, ray_bundle):
        rgb = direction_colour(ray_bundle.directions)
        return {"rgb": rgb, "accumulation": torch.ones_like(rgb[..., :1])}

    def get_loss_dict(self, outputs, batch, metrics_dict=None):
        return {}

    def get_image_metrics_and_images(self, outputs, batch):
        metrics: Dict[str, float] = {"psnr": psnr_on_white(outputs["rgb"], batch["image"])}
        metrics["mask_fraction"] = float(batch["mask"].mean())
        return metrics, {"img": outputs["rgb"]}


def _pipeline(scene, **datamanager_overrides):
    config = TomatoPipelineConfig(
        datamanager=TomatoDataManagerConfig(
            data=scene, dataparser=NerfstudioDataParserConfig(), **datamanager_overrides
        ),
        model=DirectionColourModelConfig(),
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return config.setup(device="cpu", test_mode="val")


def _expected_psnr(pipeline, image_index: int, scale: int) -> float:
    """Independent reference: camera intrinsics / s built by hand, GT averaged over s x s blocks with numpy."""
    dataset = pipeline.datamanager.eval_dataset
    camera = dataset.cameras[image_index : image_index + 1]
    w, h = int(camera.width) // scale, int(camera.height) // scale
    scaled = Cameras(
        camera_to_worlds=camera.camera_to_worlds,
        fx=camera.fx / scale, fy=camera.fy / scale, cx=camera.cx / scale, cy=camera.cy / scale,
        width=w, height=h, camera_type=CameraType.PERSPECTIVE,
    )
    rgb = direction_colour(scaled.generate_rays(camera_indices=0).directions)
    image = np.asarray(Image.open(dataset.image_filenames[image_index]).convert("RGBA")).astype(np.float64) / 255.0
    image = image[: h * scale, : w * scale]
    premultiplied = np.concatenate([image[..., :3] * image[..., 3:], image[..., 3:]], -1)
    mean = premultiplied.reshape(h, scale, w, scale, 4).mean(axis=(1, 3))
    on_white = mean[..., :3] + (1.0 - mean[..., 3:])  # premultiplied colour over white
    return float(-10.0 * torch.log10(torch.mean((rgb.double() - torch.from_numpy(on_white)) ** 2)))


def test_multiscale_eval_reports_each_scale_and_their_mean(rgba_sphere_scene, tmp_path):
    pipeline = _pipeline(rgba_sphere_scene)
    metrics = pipeline.get_average_eval_image_metrics(output_path=tmp_path / "renders", get_std=True)
    num_eval = len(pipeline.datamanager.eval_dataset)
    for s in SCALES:
        expected = [_expected_psnr(pipeline, i, s) for i in range(num_eval)]
        assert metrics[f"psnr_{s}x"] == pytest.approx(np.mean(expected), abs=2e-3)
        assert metrics[f"psnr_{s}x_std"] == pytest.approx(np.std(expected, ddof=1), abs=2e-3)
        assert 0.0 < metrics[f"mask_fraction_{s}x"] < 0.5  # masks (from alpha) reach the model at every scale
        assert f"fps_{s}x" in metrics and f"num_rays_per_sec_{s}x" in metrics
    assert metrics["psnr"] == pytest.approx(np.mean([metrics[f"psnr_{s}x"] for s in SCALES]), abs=1e-9)
    assert "psnr_std" in metrics and "mask_fraction" in metrics
    assert len({round(metrics[f"psnr_{s}x"], 3) for s in SCALES}) == len(SCALES)  # scales really differ
    names = sorted(p.name for p in (tmp_path / "renders").iterdir())
    assert "eval_img_0000.png" in names and "eval_img_0001_8x.png" in names
    assert len(names) == num_eval * len(SCALES)
    assert Image.open(tmp_path / "renders" / "eval_img_0000_4x.png").size == (32 // 4, 32 // 4)


def test_single_scale_eval_is_plain_nerfstudio(rgba_sphere_scene):
    pipeline = _pipeline(rgba_sphere_scene, multiscale=False, plant_box_source="none")
    metrics = pipeline.get_average_eval_image_metrics(get_std=False)
    num_eval = len(pipeline.datamanager.eval_dataset)
    assert metrics["psnr"] == pytest.approx(np.mean([_expected_psnr(pipeline, i, 1) for i in range(num_eval)]), abs=2e-3)
    assert not any(key.endswith("_1x") for key in metrics)


def test_aggregate_multiscale_metrics():
    rows = [{"psnr_1x": 30.0, "psnr_2x": 32.0, "ssim_1x": 0.9, "ssim_2x": 0.8}, {"psnr_1x": 20.0, "psnr_2x": 26.0, "ssim_1x": 0.7, "ssim_2x": 0.6}]
    out = aggregate_multiscale_metrics(rows, (1, 2), get_std=True)
    assert out["psnr_1x"] == pytest.approx(25.0) and out["psnr_2x"] == pytest.approx(29.0)
    assert out["psnr"] == pytest.approx(27.0) and out["ssim"] == pytest.approx(0.75)
    assert out["psnr_std"] == pytest.approx(np.std([31.0, 23.0], ddof=1))


def test_aggregate_means_each_metric_over_the_scales_that_define_it():
    rows = [{"psnr_1x": 30.0, "psnr_2x": 32.0, "lpips_1x": 0.2}, {"psnr_1x": 20.0, "psnr_2x": 26.0, "lpips_1x": 0.4}]
    out = aggregate_multiscale_metrics(rows, (1, 2))
    assert out["lpips_1x"] == pytest.approx(0.3) and "lpips_2x" not in out
    # defined at 1x only: the plain key is the mean over that one scale, and says so
    assert out["lpips"] == pytest.approx(0.3) and out["lpips_num_scales"] == 1.0
    assert out["psnr"] == pytest.approx(27.0)
