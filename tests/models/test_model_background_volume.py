"""The 3D background of a near-background scene: switched on by the data, composited behind the plant box, and
trained through the composite (the gradients reach the plant field, the 3D background and the sky)."""

from __future__ import annotations

import pytest
import torch

from tests.models.model_training import build_pipeline


@pytest.fixture(scope="module")
def near_pipeline(near_plant_scene):
    torch.manual_seed(0)
    return build_pipeline("tomato-nerf-fast", near_plant_scene, 256)


def _grad_norm(module: torch.nn.Module) -> float:
    return float(sum(p.grad.abs().sum() for p in module.parameters() if p.grad is not None))


def test_the_near_scene_switches_on_the_3d_background_and_its_proposal_loss(near_pipeline):
    model = near_pipeline.model
    assert model.background_volume is not None and model.background_field is not None
    _, losses, _ = near_pipeline.get_train_loss_dict(step=0)
    assert "background_interlevel_loss" in losses and "silhouette_loss" in losses
    groups = model.get_param_groups()
    volume = set(map(id, model.background_volume.parameters()))
    assert volume <= set(map(id, groups["fields"] + groups["proposal_networks"]))


def test_the_rgb_loss_reaches_the_plant_field_the_3d_background_and_the_sky(near_pipeline):
    model = near_pipeline.model
    model.zero_grad(set_to_none=True)
    _, losses, _ = near_pipeline.get_train_loss_dict(step=0)
    losses["rgb_loss"].backward()
    assert _grad_norm(model.field) > 0
    assert _grad_norm(model.background_volume.field) > 0
    assert _grad_norm(model.background_field) > 0


def test_the_silhouette_loss_never_reaches_the_background(near_pipeline):
    model = near_pipeline.model
    model.zero_grad(set_to_none=True)
    _, losses, _ = near_pipeline.get_train_loss_dict(step=0)
    losses["silhouette_loss"].backward()
    assert _grad_norm(model.field) > 0
    assert _grad_norm(model.background_volume) == 0 and _grad_norm(model.background_field) == 0


def test_the_background_volume_has_no_density_inside_the_plant_box(near_pipeline):
    model = near_pipeline.model
    box = model.scene_model.plant_scene_box().aabb
    inside = box[0] + torch.rand(500, 3) * (box[1] - box[0])
    assert torch.all(model.background_volume.density_fns[0](inside) == 0)
    outside = box[1] + 0.05 + torch.rand(500, 3)
    assert torch.all(model.background_volume.density_fns[0](outside) > 0)


def test_background_model_direction_overrides_the_scene_models_choice(near_plant_scene):
    pipeline = build_pipeline("tomato-nerf-fast", near_plant_scene, 64, background_model="direction")
    assert pipeline.model.scene_model.background == "volume"
    assert pipeline.model.background_volume is None and pipeline.model.background_field is not None


def test_eval_renders_a_whole_image_with_the_background_depth(near_pipeline):
    model = near_pipeline.model
    model.eval()
    try:
        camera = near_pipeline.datamanager.eval_dataset.cameras[0:1].to(model.device)
        with torch.no_grad():
            outputs = model.get_outputs_for_camera(camera)
    finally:
        model.train()
    height, width = int(camera.height), int(camera.width)
    assert outputs["rgb"].shape == (height, width, 3) and bool(torch.isfinite(outputs["rgb"]).all())
    assert outputs["background_depth"].shape == (height, width, 1)
