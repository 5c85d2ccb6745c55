"""Helpers for the extreme-value tests: the naive textbook formulas, a float64 reference, tiny models.

The naive forms are what a NeRF implementation typically writes first; each extreme test shows one of
them breaking where ours does not.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Dict, Iterable, Tuple

import numpy as np
import torch
from torch import Tensor


# ------------------------------------------------------------------------------------------- naive forms
def exclusive(values: Tensor) -> Tensor:
    """sum_{j<i} values_j along the sample axis (-2)."""
    return torch.cat([torch.zeros_like(values[..., :1, :]), torch.cumsum(values[..., :-1, :], dim=-2)], dim=-2)


def naive_alpha(densities: Tensor, deltas: Tensor) -> Tensor:
    """alpha = 1 - exp(-sigma delta): rounds to 0 below tau ~ 6e-8 in float32; NaN for inf * 0."""
    return 1.0 - torch.exp(-densities * deltas)


def naive_weights_cumprod(densities: Tensor, deltas: Tensor) -> Tensor:
    """w_i = alpha_i prod_{j<i} (1 - alpha_j) (NeRF's cumprod)."""
    alpha = naive_alpha(densities, deltas)
    survive = torch.cat([torch.ones_like(alpha[..., :1, :]), 1.0 - alpha[..., :-1, :]], dim=-2)
    return alpha * torch.cumprod(survive, dim=-2)


def naive_weights_log(densities: Tensor, deltas: Tensor) -> Tensor:
    """T_i = exp(sum_{j<i} log(1 - alpha_j)): log(0) = -inf at an opaque sample, NaN gradient."""
    alpha = naive_alpha(densities, deltas)
    return alpha * torch.exp(exclusive(torch.log(1.0 - alpha)))


def naive_weights_cancelling(densities: Tensor, deltas: Tensor) -> Tensor:
    """T_i = exp(-(cumsum(tau)_i - tau_i)): the inclusive sum swallows earlier small tau next to a huge one."""
    tau = densities * deltas
    return naive_alpha(densities, deltas) * torch.exp(-(torch.cumsum(tau, dim=-2) - tau))


def naive_weights_clamped(densities: Tensor, deltas: Tensor, tau_max: float = 1e4) -> Tensor:
    """tau = clamp(sigma delta, 0, tau_max): torch's clamp has zero gradient AT the bound, i.e. at sigma = 0."""
    tau = (densities * deltas).clamp(0.0, tau_max)
    return -torch.expm1(-tau) * torch.exp(-exclusive(tau))


def naive_bce(accumulation: Tensor, mask: Tensor) -> Tensor:
    """-(m log a + (1 - m) log(1 - a)): inf at a = 0 (plant) and a = 1 (background)."""
    return -(mask * torch.log(accumulation) + (1.0 - mask) * torch.log(1.0 - accumulation)).mean()


# ------------------------------------------------------------------------------------------- reference
def reference_weights(densities: Tensor, deltas: Tensor) -> Tensor:
    """NeRF eqs. (2)-(4) in float64 with expm1 (the truth the float32 forms are judged against)."""
    tau = (densities.double().clamp_min(0) * deltas.double().clamp_min(0)).nan_to_num(0.0, posinf=1e300)
    return -torch.expm1(-tau) * torch.exp(-exclusive(tau))


def value_and_grad(function, densities: Tensor, *args) -> Tuple[Tensor, Tensor]:
    """function(densities, *args) and d sum(w * k) / d densities (k = 1..n weights each sample differently)."""
    densities = densities.detach().clone().requires_grad_(True)
    value = function(densities, *args)
    ramp = torch.arange(1, value.shape[-2] + 1, dtype=value.dtype).view(-1, 1)
    (value * ramp).sum().backward()
    return value.detach(), densities.grad


def all_finite(*tensors: Tensor) -> bool:
    return all(bool(torch.isfinite(t).all()) for t in tensors)


# ------------------------------------------------------------------------------------------- tiny models
def tiny_tomato_model(has_masks: bool = True, background_color: str = "random"):
    """A Tomato-NeRF model small enough to run 65536 rays on a CPU: plant box [-0.3, 0.3]^3 in [-1, 1]^3."""
    from nerfstudio.data.scene_box import SceneBox

    from tomato_nerf.data.scene_model import SceneModel
    from tomato_nerf.models.tomato_nerf import TomatoNeRFModelConfig

    config = TomatoNeRFModelConfig(
        implementation="torch", num_levels=2, log2_hashmap_size=10, min_res=4, max_res=16, hidden_dim=8,
        geo_feat_dim=4, hidden_dim_color=8, num_layers_color=1, sh_levels=1,
        num_proposal_samples_per_ray=(6,), num_nerf_samples_per_ray=3,
        proposal_net_args_list=[{"num_levels": 2, "min_res": 4, "max_res": 8, "log2_hashmap_size": 10, "hidden_dim": 4}],
        smoothness_num_points=64, background_color=background_color,
    )
    scene_model = SceneModel(plant_box=((-0.3, -0.3, -0.3), (0.3, 0.3, 0.3)), plant_box_source="masks", reason="test",
                             has_masks=has_masks, has_alpha=False, pixel_footprint=0.01)
    metadata = {"scene_model": scene_model}
    model = config.setup(scene_box=SceneBox(aabb=torch.tensor([[-1.0] * 3, [1.0] * 3])), num_train_data=1, metadata=metadata)
    model.train()
    return model


def ray_bundle(origins: Tensor, directions: Tensor, nears=None, fars=None):
    from nerfstudio.cameras.rays import RayBundle

    n = origins.shape[0]
    directions = directions / directions.norm(dim=-1, keepdim=True)
    return RayBundle(
        origins=origins, directions=directions, pixel_area=torch.full((n, 1), 1e-6),
        camera_indices=torch.zeros((n, 1), dtype=torch.long), nears=nears, fars=fars,
    )


def rays_at_the_plant(n: int, seed: int = 0):
    """n rays from a 2 m orbit aimed at points inside the plant box."""
    generator = torch.Generator().manual_seed(seed)
    angle = torch.rand(n, generator=generator) * 2 * torch.pi
    origins = torch.stack([2 * torch.cos(angle), 2 * torch.sin(angle), torch.full_like(angle, 0.5)], dim=-1)
    targets = (torch.rand(n, 3, generator=generator) - 0.5) * 0.4
    return ray_bundle(origins, targets - origins)


def model_loss_and_grads(model, bundle, image: Tensor, mask: Tensor) -> Tuple[Dict[str, Tensor], Dict[str, Tensor], Dict[str, Tensor]]:
    """Forward, every loss term, backward: (outputs, losses, gradients by parameter name)."""
    model.zero_grad(set_to_none=True)
    outputs = model(bundle)
    batch = {"image": image, "mask": mask}
    losses = model.get_loss_dict(outputs, batch, model.get_metrics_dict(outputs, batch))
    sum(losses.values()).backward()
    grads = {name: p.grad for name, p in model.named_parameters() if p.grad is not None}
    return outputs, losses, grads


def assert_outputs_losses_grads_finite(outputs, losses, grads, needs_grads: Iterable[str] = ("field",)) -> None:
    for key in ("rgb", "accumulation", "depth", "expected_depth"):
        assert all_finite(outputs[key]), key
    for key, value in losses.items():
        assert all_finite(value), (key, value)
    for name, grad in grads.items():
        assert all_finite(grad), name
    for prefix in needs_grads:
        assert any(name.startswith(prefix) for name in grads), f"no gradient reached {prefix}"


# ------------------------------------------------------------------------------------------- scenes
def scaled_scene(scene: Path, target: Path, scale: float) -> Path:
    """The same images and masks with every camera position multiplied by ``scale`` (metres -> scale m)."""
    shutil.copytree(scene, target, ignore=shutil.ignore_patterns("depth", "gt_points.ply", "preview.png"))
    meta = json.loads((target / "transforms.json").read_text())
    for frame in meta["frames"]:
        matrix = np.array(frame["transform_matrix"], dtype=np.float64)
        matrix[:3, 3] *= scale
        frame["transform_matrix"] = matrix.tolist()
        frame.pop("depth_file_path", None)
    (target / "transforms.json").write_text(json.dumps(meta))
    return target
