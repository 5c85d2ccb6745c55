"""tiny-nerf end to end: registry, training that improves, and nerfstudio's own ns-eval / ns-export / ns-viewer."""

from __future__ import annotations

import json
import socket
import subprocess
import time
from pathlib import Path

import pytest
import torch

from tests.conftest import ns_command
from tests.models.model_training import build_pipeline, psnr_on_fixed_rays, train_steps

SMALL = {"num_layers": 4, "layer_width": 64}


def test_our_methods_are_discovered_by_nerfstudios_registry():
    from nerfstudio.plugins.registry import discover_methods

    methods, descriptions = discover_methods()
    for name in ("tiny-nerf", "tomato-nerf", "tomato-nerf-fast", "tomato-nerf-big"):
        assert name in methods and name in descriptions
        assert methods[name].method_name == name


def test_tiny_nerf_flags_build_the_study_variants(tiny_plant_scene):
    pipeline = build_pipeline("tiny-nerf", tiny_plant_scene, 64, num_layers=16, num_frequencies=24, num_samples=55)
    field = pipeline.model.field
    assert field.position_encoding.get_out_dim() == 3 + 3 * 2 * 24
    assert len([m for m in field.mlp.modules() if isinstance(m, torch.nn.Linear)]) == 16
    assert pipeline.model.sampler.num_samples == 55
    history = train_steps(pipeline, 2, lr=5e-4)
    assert all(torch.isfinite(torch.tensor(list(h.values()))).all() for h in history)


@pytest.mark.slow
def test_30_iterations_on_a_32px_synthetic_scene_raise_psnr(tiny_plant_scene):
    torch.manual_seed(0)
    pipeline = build_pipeline("tiny-nerf", tiny_plant_scene, 512, **SMALL)
    before = psnr_on_fixed_rays(pipeline)
    train_steps(pipeline, 30, lr=5e-3)
    after = psnr_on_fixed_rays(pipeline)
    assert after > before + 2.0, (before, after)


@pytest.fixture(scope="module")
def trained_tiny_nerf(tiny_plant_scene, tmp_path_factory) -> Path:
    """A checkpoint from a real `ns-train tiny-nerf` run (30 iterations, CPU); returns its config.yml."""
    out = tmp_path_factory.mktemp("tiny_nerf_run")
    command = [
        ns_command("ns-train"), "tiny-nerf", "--data", str(tiny_plant_scene), "--output-dir", str(out),
        "--max-num-iterations", "30", "--vis", "tensorboard", "--machine.device-type", "cpu",
        "--pipeline.model.num-layers", "4", "--pipeline.model.layer-width", "64",
        "--pipeline.datamanager.train-num-rays-per-batch", "512",
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    configs = list(out.rglob("config.yml"))
    assert len(configs) == 1 and list(configs[0].parent.glob("nerfstudio_models/step-*.ckpt"))
    return configs[0]


@pytest.mark.slow
def test_ns_eval_writes_psnr_ssim_lpips(trained_tiny_nerf, tmp_path):
    output = tmp_path / "eval.json"
    result = subprocess.run(
        [ns_command("ns-eval"), "--load-config", str(trained_tiny_nerf), "--output-path", str(output)],
        capture_output=True, text=True, timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    metrics = json.loads(output.read_text())["results"]
    assert {"psnr", "ssim"} <= set(metrics) and 5.0 < metrics["psnr"] < 60.0
    from tomato_nerf.metrics import get_lpips

    if get_lpips() is not None:  # weights fetched by `make install`
        assert 0.0 < metrics["lpips"] < 1.0


@pytest.mark.slow
def test_ns_export_pointcloud_writes_points(trained_tiny_nerf, tmp_path):
    result = subprocess.run(
        [
            ns_command("ns-export"), "pointcloud", "--load-config", str(trained_tiny_nerf), "--output-dir", str(tmp_path),
            "--num-points", "2000", "--normal-method", "open3d", "--remove-outliers", "False",
        ],
        capture_output=True, text=True, timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    import open3d as o3d

    cloud = o3d.io.read_point_cloud(str(tmp_path / "point_cloud.ply"))
    assert len(cloud.points) >= 1000


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.mark.slow
def test_ns_viewer_serves_on_loopback_and_the_render_path_gives_rgb_depth_accumulation(trained_tiny_nerf):
    port = _free_port()
    viewer = subprocess.Popen(
        [
            ns_command("ns-viewer"), "--load-config", str(trained_tiny_nerf),
            "--viewer.websocket-host", "127.0.0.1", "--viewer.websocket-port", str(port),
        ],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        deadline = time.time() + 180
        connected = False
        while time.time() < deadline and viewer.poll() is None and not connected:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                connected = True
            except OSError:
                time.sleep(1)
        assert connected, f"viewer did not listen on {port}; exit code {viewer.poll()}"
    finally:
        viewer.terminate()
        viewer.wait(timeout=30)
    # the viewer renders a camera with model.get_outputs_for_camera and reads rgb / depth / accumulation
    from nerfstudio.utils.eval_utils import eval_setup

    _, pipeline, _, _ = eval_setup(trained_tiny_nerf, test_mode="inference")
    camera = pipeline.datamanager.train_dataset.cameras[0:1]
    outputs = pipeline.model.get_outputs_for_camera(camera)
    height, width = int(camera.height), int(camera.width)
    assert outputs["rgb"].shape == (height, width, 3)
    assert outputs["depth"].shape == (height, width, 1) and outputs["accumulation"].shape == (height, width, 1)
    assert torch.isfinite(outputs["depth"]).all()
