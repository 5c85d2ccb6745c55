"""The plant-in-background composite against merging the two sample lists in depth order, and at the extremes."""

from __future__ import annotations

import torch

from tests.models.test_model_rendering import reference_weights
from tomato_nerf.model_components.background_volume import outside_box
from tomato_nerf.model_components.rendering import TAU_MAX, composite_plant_in_background


def _rays(seed: int, rays: int = 6, background_samples: int = 20, plant_samples: int = 9):
    """Background samples on [0, 10] with no density inside the box [4, 6]; plant samples inside it."""
    generator = torch.Generator().manual_seed(seed)
    edges = torch.sort(torch.rand(rays, background_samples + 1, generator=generator) * 10, dim=-1).values
    starts, ends = edges[:, :-1], edges[:, 1:]
    middle = 0.5 * (starts + ends)
    in_box = (middle >= 4) & (middle <= 6)
    sigma = torch.rand(rays, background_samples, generator=generator) * 0.6 * (~in_box)
    plant_edges = 4 + 2 * torch.sort(torch.rand(rays, plant_samples + 1, generator=generator), dim=-1).values
    plant_sigma = torch.rand(rays, plant_samples, generator=generator) * 3
    return {
        "middle": middle,
        "delta": ends - starts,
        "sigma": sigma,
        "rgb": torch.rand(rays, background_samples, 3, generator=generator),
        "plant_middle": 0.5 * (plant_edges[:, :-1] + plant_edges[:, 1:]),
        "plant_delta": plant_edges[:, 1:] - plant_edges[:, :-1],
        "plant_sigma": plant_sigma,
        "plant_rgb": torch.rand(rays, plant_samples, 3, generator=generator),
    }


def _merged_reference(r):
    """Both sample lists sorted by depth, then ordinary volume rendering (float64, one sample at a time)."""
    middle = torch.cat([r["middle"], r["plant_middle"]], dim=1)
    order = torch.argsort(middle, dim=1)
    take = lambda x: torch.gather(x, 1, order if x.dim() == 2 else order[..., None].expand_as(x))  # noqa: E731
    sigma = take(torch.cat([r["sigma"], r["plant_sigma"]], dim=1))[..., None]
    delta = take(torch.cat([r["delta"], r["plant_delta"]], dim=1))[..., None]
    rgb = take(torch.cat([r["rgb"], r["plant_rgb"]], dim=1))
    weights = reference_weights(sigma, delta)
    return (weights * rgb.double()).sum(dim=1), 1 - weights.sum(dim=1)


def _kernel(r):
    from tomato_nerf.model_components.rendering import optical_depth, render_weights

    plant_tau = optical_depth(r["plant_sigma"][..., None], r["plant_delta"][..., None]).sum(dim=1)
    plant_rgb = (render_weights(r["plant_sigma"][..., None], r["plant_delta"][..., None]) * r["plant_rgb"]).sum(dim=1)
    tau = optical_depth(r["sigma"][..., None], r["delta"][..., None])
    behind = (r["middle"] > 4)[..., None]
    return composite_plant_in_background(tau, r["rgb"], behind, plant_tau, plant_rgb)


def test_composite_equals_rendering_the_merged_sample_lists():
    for seed in range(3):
        r = _rays(seed)
        rgb, _, _, residual = _kernel(r)
        reference_rgb, reference_residual = _merged_reference(r)
        assert torch.allclose(rgb.double(), reference_rgb, atol=1e-5)
        assert torch.allclose(residual.double(), reference_residual, atol=1e-5)


def test_an_opaque_plant_hides_everything_behind_it_and_nothing_in_front():
    r = _rays(4)
    r["plant_sigma"] = torch.full_like(r["plant_sigma"], 1e6)
    rgb, weights, plant_transmittance, residual = _kernel(r)
    behind = r["middle"] > 4
    assert torch.all(weights[behind] == 0)
    from tomato_nerf.model_components.rendering import render_weights

    alone = render_weights(r["sigma"][..., None], r["delta"][..., None])
    assert torch.allclose(weights[~behind], alone[~behind])  # what lies in front does not see the plant
    assert torch.all(residual == 0)
    assert torch.all(torch.isfinite(rgb))
    assert torch.all(plant_transmittance > 0)


def test_extreme_optical_depths_stay_finite_with_finite_gradients():
    r = _rays(5)
    tau = torch.full((6, 20, 1), TAU_MAX, requires_grad=True)
    plant_tau = torch.full((6, 1), TAU_MAX, requires_grad=True)
    plant_rgb = torch.rand(6, 3, requires_grad=True)
    rgb, weights, _, residual = composite_plant_in_background(tau, r["rgb"], (r["middle"] > 4)[..., None], plant_tau, plant_rgb)
    (rgb.sum() + residual.sum()).backward()
    for value in (rgb, weights, residual, tau.grad, plant_tau.grad, plant_rgb.grad):
        assert torch.all(torch.isfinite(value))
    tiny = torch.full((6, 20, 1), 1e-12, requires_grad=True)
    rgb, weights, _, _ = composite_plant_in_background(tiny, r["rgb"], (r["middle"] > 4)[..., None], plant_tau * 0, plant_rgb)
    weights.sum().backward()
    assert torch.all(weights > 0) and torch.all(tiny.grad > 0)  # a faint medium keeps weight and gradient


def test_outside_box_is_false_inside_and_on_the_faces():
    box = torch.tensor([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    points = torch.tensor([[0.5, 1.0, 1.5], [1.0, 2.0, 3.0], [1.01, 1.0, 1.0], [-0.1, 0.0, 0.0]])
    assert outside_box(points, box)[:, 0].tolist() == [False, False, True, True]
