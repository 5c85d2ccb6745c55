"""tiny-nerf end to end: registry, training that improves, and nerfstudio's own ns-eval / ns-export / ns-viewer."""

from __future__ import annotations

import random
import socket
import subprocess
import time
from pathlib import Path

import pytest
import torch

from tests.conftest import ns_command
from tests.models.model_training import build_pipeline, ns_eval, ns_train, psnr_on_held_out_views, run_ns, train_steps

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


@pytest.mark.parametrize("seed", [42, 0, 2])  # ns-train's seed, and two seeds whose ReLU-output start is dead
def test_the_default_tiny_nerf_starts_alive_so_gradients_reach_every_layer(tiny_plant_scene, seed):
    """A ReLU density output on the fresh 8 x 256 MLP is 0 on every sample for these seeds (measured: 6 of 9 seeds),
    so the loss has no gradient and training never starts; the default softplus output cannot die."""
    random.seed(seed)
    torch.manual_seed(seed)
    pipeline = build_pipeline("tiny-nerf", tiny_plant_scene, 256)
    ray_bundle, batch = pipeline.datamanager.next_train(0)
    model = pipeline.model
    ray_samples = model.sampler(model.collider(ray_bundle))
    density, _ = model.field.get_density(ray_samples)
    assert float((density > 0).float().mean()) > 0.99
    loss = model.get_loss_dict(model(ray_bundle), batch)["rgb_loss"]
    loss.backward()
    first_layer = next(p for p in model.field.mlp.parameters() if p.dim() == 2)
    assert float(first_layer.grad.abs().sum()) > 0.0 and float(model.field.density_head.weight.grad.abs().sum()) > 0.0


@pytest.mark.slow
def test_30_iterations_on_a_32px_synthetic_scene_raise_psnr_on_held_out_views(tiny_plant_scene):
    """PSNR on the test split's 2 whole views (never trained on), not on training rays, so it fails when eval
    cameras or eval rendering are wrong (pose convention, ray generation, background) even if training fits its
    own rays; the best-constant-colour floor fails a model that learns only the mean colour (no geometry).
    Measured (4 x 64 MLP, 512 rays, lr 5e-3) on torch seeds 0, 1, 2: 11.9-13.0 -> 16.7-18.3 dB (+3.6 to +5.9)
    after 30 steps, best constant colour 14.2 dB; 3 steps (1/10) give +0.4 to +0.8 dB, 12.8-13.4 dB: both fail."""
    random.seed(0)
    torch.manual_seed(0)
    pipeline = build_pipeline("tiny-nerf", tiny_plant_scene, 512, **SMALL)
    train_names = set(pipeline.datamanager.train_dataset.image_filenames)
    held_out = pipeline.datamanager.eval_dataset
    assert len(held_out) >= 2 and not train_names & set(held_out.image_filenames)
    blend = pipeline.model.renderer_rgb.blend_background
    images = torch.stack([blend(held_out[i]["image"])[..., :3] for i in range(len(held_out))])
    floor = float(-10 * torch.log10(torch.mean((images - images.mean(dim=(0, 1, 2))) ** 2)))
    before = psnr_on_held_out_views(pipeline)
    train_steps(pipeline, 30, lr=5e-3)
    after = psnr_on_held_out_views(pipeline)
    assert after > before + 2.0 and after > floor + 1.0, (before, after, floor)


@pytest.fixture(scope="module")
def trained_tiny_nerf(tiny_plant_scene, tmp_path_factory) -> Path:
    """A checkpoint from a real `ns-train tiny-nerf` run (30 iterations, CPU); returns its config.yml."""
    return ns_train(
        "tiny-nerf", tiny_plant_scene, tmp_path_factory.mktemp("tiny_nerf_run"), 30,
        "--pipeline.model.num-layers", "4", "--pipeline.model.layer-width", "64",
        "--pipeline.datamanager.train-num-rays-per-batch", "512",
    )


@pytest.mark.slow
def test_ns_eval_scores_the_trained_checkpoint_on_the_held_out_views(trained_tiny_nerf, tmp_path):
    """ns-eval's PSNR is that of the saved checkpoint on the test views: it equals the mean PSNR of rendering them
    in-process from the same checkpoint (catches ns-eval scoring other images, another background, other cameras
    or a metric of its own), and lies above 12.5 dB. LPIPS is always reported (its weights are
    fetched at install and a missing file fails loudly), so a missing key fails here instead of being skipped.
    Measured: ns-eval 13.54 dB, in-process 13.54 dB (30 ns-train steps stay below the best constant colour,
    14.2 dB, which the in-process training test above asks for instead)."""
    from nerfstudio.utils.eval_utils import eval_setup

    metrics = ns_eval(trained_tiny_nerf, tmp_path / "eval.json")
    assert {"psnr", "ssim", "lpips"} <= set(metrics) and 0.0 < metrics["lpips"] < 1.0
    _, pipeline, _, _ = eval_setup(trained_tiny_nerf, test_mode="test")
    held_out = pipeline.datamanager.eval_dataset
    blend = pipeline.model.renderer_rgb.blend_background
    images = [blend(held_out[i]["image"])[..., :3] for i in range(len(held_out))]
    model = pipeline.model
    with torch.no_grad():  # ns-eval's PSNR: the mean over the views of each view's
        rendered = [model.get_outputs_for_camera(held_out.cameras[i : i + 1].to(model.device))["rgb"] for i in range(len(held_out))]
    in_process = float(torch.stack([-10 * torch.log10(torch.mean((rgb - image) ** 2)) for rgb, image in zip(rendered, images)]).mean())
    assert metrics["psnr"] == pytest.approx(in_process, abs=0.05) and metrics["psnr"] > 12.5, (metrics, in_process)


@pytest.mark.slow
def test_ns_export_pointcloud_writes_points_seen_by_the_training_cameras(trained_tiny_nerf, tiny_plant_scene, tmp_path):
    """Every exported point comes from a training ray, so in the world frame it lies in front of and inside the
    image of at least one training camera of transforms.json (30 steps of tiny-nerf do not yet put it on the plant).
    Fails when the export's world frame is wrong (dataparser transform or scale not undone, or applied twice),
    not just when no file is written."""
    import json

    import numpy as np
    import open3d as o3d

    run_ns(
        "ns-export", "pointcloud", "--load-config", str(trained_tiny_nerf), "--output-dir", str(tmp_path),
        "--num-points", "2000", "--normal-method", "open3d", "--remove-outliers", "False", "--save-world-frame", "True",
    )
    points = np.asarray(o3d.io.read_point_cloud(str(tmp_path / "point_cloud.ply")).points)
    meta = json.loads((tiny_plant_scene / "transforms.json").read_text())
    train = set(meta["train_filenames"])
    seen = np.zeros(len(points), dtype=bool)
    for frame in (f for f in meta["frames"] if f["file_path"] in train):
        w2c = np.linalg.inv(np.array(frame["transform_matrix"]))
        cam = points @ w2c[:3, :3].T + w2c[:3, 3]
        z = -cam[:, 2]  # OpenGL camera: looks down -z
        u = meta["fl_x"] * cam[:, 0] / z + meta["cx"]
        v = -meta["fl_y"] * cam[:, 1] / z + meta["cy"]
        seen |= (z > 0) & (u >= 0) & (u <= meta["w"]) & (v >= 0) & (v <= meta["h"])
    assert len(points) >= 1000 and seen.mean() > 0.99, (len(points), seen.mean())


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


@pytest.fixture(scope="module")
def lego_50px(shared_data, tmp_path_factory) -> Path:
    """The real lego400 scene (official split) at 50 x 50 px: 100 training views, 8 test views."""
    from tomato_nerf.data.blender_scene import blender_to_nerfstudio

    out = tmp_path_factory.mktemp("lego50") / "lego"
    return blender_to_nerfstudio(shared_data / "lego400", out, 50, max_frames={"val": 8, "test": 8})


@pytest.mark.slow
def test_tiny_nerf_on_real_lego_beats_the_best_constant_colour_by_far(lego_50px):
    """A broken model (no geometry, no view-dependent colour) can at best paint every pixel one colour; the
    PSNR of the best such colour (the held-out views' own mean, on the black evaluation background) is the floor.
    Measured (4 x 128 MLP, 512 rays, lr 3e-3, softplus density, this training loop): floor 12.1 dB; seeds 0-2 give
    17.5-19.5 dB after 200 steps and 18.1-20.8 dB after 400; seeded as here, 17.0 dB inside the full suite (state
    left by earlier tests changes the trajectory). With the old ReLU output a CI run failed at 16.0 dB after 250
    steps (floor + 4 asked). Hence 400 steps and floor + 3 dB. Python's `random` picks the image order in
    nerfstudio's cache loader, so it is seeded too."""
    random.seed(0)
    torch.manual_seed(0)
    pipeline = build_pipeline("tiny-nerf", lego_50px, 512, num_layers=4, layer_width=128)
    train_steps(pipeline, 400, lr=3e-3)
    pipeline.eval()
    metrics = pipeline.get_average_eval_image_metrics()
    images = torch.stack([pipeline.datamanager.eval_dataset[i]["image"] for i in range(len(pipeline.datamanager.eval_dataset))])
    on_black = images[..., :3] * images[..., 3:]
    best_constant_mse = torch.mean((on_black - on_black.mean(dim=(0, 1, 2))) ** 2)
    floor = float(-10 * torch.log10(best_constant_mse))
    print(f"lego 50 px: {metrics['psnr']:.2f} dB vs best constant {floor:.2f} dB")
    assert metrics["psnr"] > floor + 3.0, (metrics["psnr"], floor)
