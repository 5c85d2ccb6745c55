"""`tomato-nerf demo` end to end at a toy size: every stage runs and the report holds real numbers."""

from __future__ import annotations

import json
import math

import pytest


@pytest.mark.slow
def test_demo_writes_a_report_with_image_and_cloud_metrics(tmp_path):
    from tomato_nerf.demo import Demo

    target = tmp_path / "demo"
    Demo(output_dir=target, views=16, res=32, iterations=60, rays_per_batch=1024, num_points=2000, max_minutes=3).main()
    report = json.loads((target / "report.json").read_text())
    assert report["steps"] >= 1 and 10.0 < report["image_metrics"]["psnr"] < 60.0
    assert math.isfinite(report["cloud_to_truth_mm"]["mean"]) and report["cloud_to_truth_mm"]["mean"] > 0
    for path in report["files"].values():  # paths point into the final folder, not the staging one
        assert path.startswith(str(target.resolve())) and (target / path[len(str(target.resolve())) + 1 :]).exists()
    assert (target / "report.md").read_text().startswith("# Tomato-NeRF demo")
    assert [p.name for p in tmp_path.iterdir()] == ["demo"]  # no staging folder left behind
