"""`tomato-nerf demo` end to end at a toy size: every stage runs and the report holds the numbers a trained model gives."""

from __future__ import annotations

import json
import math

import pytest

# 16 views at 32 px, 60 steps of 1024 rays: the smallest demo whose model has clearly learnt the plant.
ITERATIONS = 60


@pytest.mark.slow
def test_demo_trains_a_model_that_renders_held_out_views_and_puts_its_cloud_on_the_plant(tmp_path):
    """Bounds from the demo's own numbers, so a model that trained too little (a wrong learning rate, a loss that
    does not reach the field, a wall-clock cap that stops it early) or a cloud in the wrong frame / off the plant
    (export without the world frame, a wrong scene box or dataparser transform) fails, not just a crash.

    Measured at this size (`Demo(views=16, res=32, iterations=60, rays_per_batch=1024)`), plant seeds 0, 1, 2:
    PSNR (mean of 4 scales) 24.3 / 24.4 / 22.4 dB, SSIM 0.70 / 0.71 / 0.66, LPIPS 0.08 / 0.10 / 0.09,
    cloud->truth mean 6.0 / 5.8 / 7.4 % and median 3.8 / 3.0 / 3.2 % of the plant's height, 72 / 77 / 78 % of the points within 5 % of the box
    diagonal. With 6 iterations (1/10), seeds 0, 1: 15.4 / 15.8 dB, SSIM 0.21 / 0.23, LPIPS 0.42 / 0.42,
    mean 19.4 / 19.4 %, median 19.4 / 18.9 %, 9 / 8 % of the points near the truth: it fails every bound below.
    (The full `make demo`, 48 views at 64 px and 400 steps: 27.9 dB, SSIM 0.89, 7.6 mm = 0.92 %.)"""
    from tomato_nerf.demo import Demo

    target = tmp_path / "demo"
    # a generous cap: on a busy 2-core machine 60 steps took 220 s; the test is about quality, not the cap
    Demo(output_dir=target, views=16, res=32, iterations=ITERATIONS, rays_per_batch=1024, num_points=2000, max_minutes=15).main()
    report = json.loads((target / "report.json").read_text())
    assert report["steps"] == ITERATIONS
    image, height_mm = report["image_metrics"], 1000 * report["scene"]["plant_height_m"]
    assert image["psnr"] > 20.0 and image["ssim"] > 0.5 and image["lpips"] < 0.2, image
    cloud = report["cloud_to_truth_mm"]
    assert math.isfinite(cloud["mean"]) and 0 < cloud["mean"] < 0.11 * height_mm, cloud["mean"] / height_mm
    assert cloud["median"] < 0.07 * height_mm, cloud["median"] / height_mm
    near = next(f for f in report["fscore"] if f["threshold_fraction_of_diagonal"] == 0.05)
    assert near["precision"] > 0.6, near  # share of the cloud's points within 5 % of the diagonal of the truth
    assert report["cloud_to_truth_mean_percent_of_height"] == pytest.approx(100 * cloud["mean"] / height_mm)
    for path in report["files"].values():  # paths point into the final folder, not the staging one
        assert path.startswith(str(target.resolve())) and (target / path[len(str(target.resolve())) + 1 :]).exists()
    markdown = (target / "report.md").read_text()
    assert markdown.startswith("# Tomato-NeRF demo") and "## Plant traits" in markdown
    # the traits stage measured the cloud (no error line) and scored it against the synthetic truth (measured:
    # the plant's height 10 % off, no fruit found in the 2000-point toy cloud)
    traits = report["traits"]
    assert "measured" in traits, traits.get("error")
    measured, score = traits["measured"], traits["against_truth"]
    assert measured["units"]["metric"] and measured["fruit_count"] == score["found_count"] == len(measured["fruit"])
    assert math.isfinite(measured["plant"]["height_m"]) and score["height_error"] < 0.25, score
    assert (target / "traits" / "traits.png").exists() and (target / "traits" / "traits.json").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["demo"]  # no staging folder left behind
