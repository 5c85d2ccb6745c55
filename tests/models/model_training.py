"""Helpers for the model tests: build a registered method's pipeline in-process and train it briefly."""

from __future__ import annotations

import copy
import warnings
from pathlib import Path
from typing import Dict, List

import torch


def build_pipeline(method: str, data: Path, rays: int, **model_overrides):
    from nerfstudio.configs.method_configs import all_methods

    config = copy.deepcopy(all_methods[method])  # the registry's object stays as registered for the next test
    config.machine.device_type = "cpu"
    config.pipeline.datamanager.data = data
    config.pipeline.datamanager.train_num_rays_per_batch = rays
    config.pipeline.datamanager.eval_num_rays_per_batch = rays
    for key, value in model_overrides.items():
        setattr(config.pipeline.model, key, value)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pipeline = config.pipeline.setup(device="cpu", test_mode="val")
    pipeline.train()
    return pipeline


def train_steps(pipeline, steps: int, lr: float) -> List[Dict[str, float]]:
    """Adam on all parameters with the model's own callbacks; returns every step's loss terms."""
    from nerfstudio.engine.callbacks import TrainingCallbackAttributes, TrainingCallbackLocation

    model = pipeline.model
    optimizer = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=lr, eps=1e-15)
    callbacks = model.get_training_callbacks(TrainingCallbackAttributes(optimizers=None, grad_scaler=None, pipeline=pipeline, trainer=None))
    history = []
    for step in range(steps):
        for callback in callbacks:
            callback.run_callback_at_location(step, TrainingCallbackLocation.BEFORE_TRAIN_ITERATION)
        optimizer.zero_grad(set_to_none=True)
        _, losses, _ = pipeline.get_train_loss_dict(step=step)
        sum(losses.values()).backward()
        optimizer.step()
        for callback in callbacks:
            callback.run_callback_at_location(step, TrainingCallbackLocation.AFTER_TRAIN_ITERATION)
        history.append({k: float(v) for k, v in losses.items()})
    return history


@torch.no_grad()
def psnr_on_held_out_views(pipeline) -> float:
    """PSNR over the eval split's whole images (views never trained on), on the renderer's eval background.

    MSE pooled over all pixels of all eval images, then -10 log10(MSE)."""
    model = pipeline.model
    dataset = pipeline.datamanager.eval_dataset
    cameras = dataset.cameras.to(model.device)
    was_training = model.training
    model.eval()
    squared_errors = []
    for index in range(len(dataset)):
        rgb = model.get_outputs_for_camera(cameras[index : index + 1])["rgb"]
        target = model.renderer_rgb.blend_background(dataset[index]["image"].to(rgb.device))[..., :3]
        squared_errors.append(((rgb - target) ** 2).flatten())
    model.train(was_training)
    return float(-10 * torch.log10(torch.cat(squared_errors).mean()))


def run_ns(command: str, *args: str, timeout: int = 900) -> None:
    """Run an installed ns-* command of this environment; fail with the tail of its stderr if it fails."""
    import subprocess

    from tests.conftest import ns_command

    result = subprocess.run([ns_command(command), *args], capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, result.stderr[-3000:]


def ns_train(method: str, data: Path, output_dir: Path, iterations: int, *flags: str) -> Path:
    """A real CPU `ns-train METHOD` run (no viewer); returns its config.yml, checking a checkpoint was saved."""
    run_ns(
        "ns-train", method, "--data", str(data), "--output-dir", str(output_dir), "--max-num-iterations",
        str(iterations), "--vis", "tensorboard", "--machine.device-type", "cpu", *flags,
    )
    configs = list(Path(output_dir).rglob("config.yml"))
    assert len(configs) == 1 and list(configs[0].parent.glob("nerfstudio_models/step-*.ckpt"))
    return configs[0]


def ns_eval(config: Path, output: Path) -> Dict[str, float]:
    """`ns-eval` on a trained run; returns its metrics."""
    import json

    run_ns("ns-eval", "--load-config", str(config), "--output-path", str(output))
    return json.loads(output.read_text())["results"]


def descend_on_term(model, ray_bundle, batch, term: str, steps: int = 6, lr: float = 1e-3) -> List[float]:
    """Adam steps on ONE loss term of the model on a fixed batch; returns the term's value before each step.

    Same rays, same stratified jitter and random points at every evaluation (fixed seed), and the proposal
    sampler asked to evaluate its networks with gradients (sampler steps < 10 do), so the values are comparable.
    """
    optimizer = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=lr, eps=1e-15)
    values = []
    for _ in range(steps):
        torch.manual_seed(2)
        model.proposal_sampler.step_cb(0)
        outputs = model(ray_bundle)
        value = model.get_loss_dict(outputs, batch, model.get_metrics_dict(outputs, batch))[term]
        values.append(float(value))
        optimizer.zero_grad(set_to_none=True)
        value.backward()
        optimizer.step()
    return values
