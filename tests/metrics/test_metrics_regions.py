"""Plant-only and background-only image metrics (region_metrics) against hand-computed values."""

from __future__ import annotations

import math

import pytest
import torch

from tomato_nerf.metrics.image_quality import image_metrics, region_metrics


def _images(size: int = 48):
    """gt = 0.5 grey; pred off by 0.1 on the plant (a centred square), by 0.2 on the background."""
    plant = torch.zeros(1, 1, size, size, dtype=torch.bool)
    plant[..., size // 4 : 3 * size // 4, size // 4 : 3 * size // 4] = True
    gt = torch.full((1, 3, size, size), 0.5)
    pred = torch.where(plant.expand_as(gt), gt + 0.1, gt + 0.2)
    return pred, gt, plant


def test_region_psnr_is_the_psnr_of_that_regions_pixels_only():
    """Catches a PSNR averaged over the whole image (or the wrong region): 20 dB on the plant (error 0.1) and
    -10 log10(0.04) = 13.98 dB on the background (error 0.2), whatever the other region holds."""
    pred, gt, plant = _images()
    metrics = region_metrics(pred, gt, plant)
    assert metrics["psnr_plant"] == pytest.approx(20.0, abs=1e-4)
    assert metrics["psnr_background"] == pytest.approx(-10 * math.log10(0.04), abs=1e-4)
    whole = image_metrics(pred, gt)["psnr"]
    assert metrics["psnr_background"] < whole < metrics["psnr_plant"]


def test_errors_outside_a_region_do_not_count_in_its_lpips_and_ssim():
    """Catches region scores that still see the other region: with a prediction exact on the plant, the plant's
    LPIPS is 0 and its SSIM ~1 however wrong the background is, and the background's are not."""
    pred, gt, plant = _images(64)
    torch.manual_seed(0)
    pred = torch.where(plant.expand_as(gt), gt, torch.rand_like(gt))
    metrics = region_metrics(pred, gt, plant)
    assert metrics["psnr_plant"] == 100.0  # exact: the cap, never inf
    assert metrics["lpips_plant"] == pytest.approx(0.0, abs=1e-6)
    assert metrics["lpips_background"] > 0.1
    assert metrics["ssim_background"] < 0.5 < metrics["ssim_plant"]


def test_a_region_without_pixels_has_no_metrics():
    """Catches a fake score (0, nan or inf) for a mask that is all plant or all background."""
    pred, gt, _ = _images()
    metrics = region_metrics(pred, gt, torch.ones(1, 1, 48, 48, dtype=torch.bool))
    assert "psnr_plant" in metrics and not any(key.endswith("_background") for key in metrics)


class _FakeCameras:
    def __init__(self, count: int) -> None:
        self.count = count

    def to(self, device):
        return self

    def __getitem__(self, index):
        return index.start


class _FakeModel(torch.nn.Module):
    """Renders view k as its ground truth off by 0.1 on the plant and 0.2 on the background (like _images)."""

    device = "cpu"

    def __init__(self, views) -> None:
        super().__init__()
        self.views = views

    def get_outputs_for_camera(self, index):
        image, mask = self.views[index]
        return {"rgb": torch.where(mask, image + 0.1, image + 0.2)}


def test_a_peer_model_rendered_view_by_view_gets_the_same_region_scores_as_a_hand_computation():
    """rendered_image_metrics (for nerfacto) renders every test view and scores it with region_metrics: the
    plant's 20 dB and the background's 13.98 dB, averaged over two views."""
    from types import SimpleNamespace

    from tomato_nerf.metrics.rendered_eval import rendered_image_metrics

    pred, gt, plant = _images()
    view = (torch.moveaxis(gt[0], 0, -1), torch.moveaxis(plant[0], 0, -1))
    dataset = [{"image": view[0], "mask": view[1]}, {"image": view[0], "mask": view[1]}]
    pipeline = SimpleNamespace(
        datamanager=SimpleNamespace(eval_dataset=_Dataset(dataset)), model=_FakeModel([view, view])
    )
    metrics = rendered_image_metrics(pipeline)
    assert metrics["psnr_plant"] == pytest.approx(20.0, abs=1e-4)
    assert metrics["psnr_background"] == pytest.approx(-10 * math.log10(0.04), abs=1e-4)
    assert metrics["psnr"] == pytest.approx(image_metrics(pred, gt)["psnr"], abs=1e-4)


class _Dataset:
    def __init__(self, items) -> None:
        self.items = items
        self.cameras = _FakeCameras(len(items))

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, index):
        return self.items[index]
