"""Train Tomato-NeRF (the CPU preset, shrunk) for a few steps in-process and report what a scale test needs."""

from __future__ import annotations

import copy
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List

import torch


@dataclass
class BriefRun:
    losses: List[Dict[str, float]]
    psnr_before: float
    psnr_after: float
    dataparser_scale: float
    plant_box: torch.Tensor
    """The plant box in the model's (normalised) coordinates, [2, 3]."""
    world_plant_box: torch.Tensor
    """Its two corners mapped back to the input poses' frame (metres of the input), [2, 3]."""


@torch.no_grad()
def fixed_ray_psnr(pipeline, seed: int = 123) -> float:
    """PSNR of the model on one fixed batch of training rays."""
    state = torch.random.get_rng_state()
    torch.manual_seed(seed)
    bundle, batch = pipeline.datamanager.next_train(0)
    torch.random.set_rng_state(state)
    model = pipeline.model
    model.eval()
    outputs = model(bundle)
    model.train()
    pred, target = model._prediction_and_target(outputs, batch)
    return float(-10.0 * torch.log10(((pred - target) ** 2).mean().clamp_min(1e-10)))


def train_briefly(scene: Path, steps: int, rays: int = 512, lr: float = 1e-2, seed: int = 0) -> BriefRun:
    from nerfstudio.configs.method_configs import all_methods

    torch.manual_seed(seed)
    config = copy.deepcopy(all_methods["tomato-nerf-fast"])  # the registry's config is shared by the session
    config.machine.device_type = "cpu"
    config.pipeline.datamanager.data = scene
    config.pipeline.datamanager.train_num_rays_per_batch = rays
    config.pipeline.datamanager.eval_num_rays_per_batch = rays
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pipeline = config.pipeline.setup(device="cpu", test_mode="val")
    pipeline.train()
    model = pipeline.model
    before = fixed_ray_psnr(pipeline)
    optimizer = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=lr, eps=1e-15)
    losses = []
    for step in range(steps):
        model.step = step
        optimizer.zero_grad(set_to_none=True)
        _, loss_dict, _ = pipeline.get_train_loss_dict(step=step)
        sum(loss_dict.values()).backward()
        optimizer.step()
        model.proposal_sampler.step_cb(step)
        losses.append({k: float(v.detach()) for k, v in loss_dict.items()})
    outputs = pipeline.datamanager.train_dataparser_outputs
    scale = float(outputs.dataparser_scale)
    transform = outputs.dataparser_transform.double()  # p_model = scale * (R p + t)
    box = pipeline.datamanager.train_dataset.metadata["scene_model"].plant_scene_box().aabb.double()
    world = (box / scale - transform[:, 3]) @ transform[:, :3]  # R^T (p / scale - t), row vectors
    return BriefRun(losses, before, fixed_ray_psnr(pipeline), scale, box.float(), world)
