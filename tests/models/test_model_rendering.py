"""Volume-rendering weights against a slow, obvious reference, and at the extremes."""

from __future__ import annotations

import pytest
import torch

from tomato_nerf.model_components.rendering import TAU_MAX, render_weights, render_weights_and_transmittance


def reference_weights(densities: torch.Tensor, deltas: torch.Tensor) -> torch.Tensor:
    """NeRF eq. (2)-(4), one sample at a time, in float64."""
    sigma, delta = densities[..., 0].double(), deltas[..., 0].double()
    out = torch.zeros_like(sigma)
    for ray in range(sigma.shape[0]):
        transmittance = 1.0
        for i in range(sigma.shape[1]):
            alpha = 1.0 - torch.exp(-sigma[ray, i] * delta[ray, i])
            out[ray, i] = transmittance * alpha
            transmittance = transmittance * (1.0 - alpha)
    return out[..., None]


def test_weights_match_the_reference_on_ordinary_values():
    torch.manual_seed(0)
    densities = torch.rand(5, 32, 1) * 20
    deltas = torch.rand(5, 32, 1) * 0.05
    assert torch.allclose(render_weights(densities, deltas).double(), reference_weights(densities, deltas), atol=1e-6)


def test_weights_sum_to_at_most_one_and_transmittance_starts_at_one():
    densities = torch.full((3, 64, 1), 50.0)
    deltas = torch.full((3, 64, 1), 0.1)
    weights, transmittance = render_weights_and_transmittance(densities, deltas)
    assert torch.all(weights.sum(dim=-2) <= 1.0 + 1e-6)
    assert torch.allclose(transmittance[:, 0], torch.ones(3, 1))
    assert torch.allclose(weights.sum(dim=-2), torch.ones(3, 1), atol=1e-5)  # opaque medium


def test_faint_medium_keeps_weight_and_gradient_where_the_naive_form_loses_them():
    densities = torch.full((1, 4, 1), 1e-12, requires_grad=True)
    deltas = torch.full((1, 4, 1), 1e-3)
    weights = render_weights(densities, deltas)
    naive_alpha = 1.0 - torch.exp(-(densities * deltas))
    assert float(naive_alpha.sum()) == 0.0  # float32 rounds 1 - exp(-1e-15) to exactly 0
    assert float(weights[0, 0]) > 0.0
    weights.sum().backward()
    assert torch.isfinite(densities.grad).all() and float(densities.grad.abs().sum()) > 0


def test_extreme_densities_and_spacings_stay_finite_with_finite_gradients():
    for density in (0.0, 1e-12, 1e10, float("inf")):
        for delta in (0.0, 1e-9, 1e6):
            densities = torch.full((2, 8, 1), density, requires_grad=True)
            deltas = torch.full((2, 8, 1), delta)
            weights, transmittance = render_weights_and_transmittance(densities, deltas)
            assert torch.isfinite(weights).all() and torch.isfinite(transmittance).all(), (density, delta)
            weights.sum().backward()
            assert torch.isfinite(densities.grad).all(), (density, delta)
            naive = 1.0 - torch.exp(-(densities.detach() * deltas))
            if density == float("inf") and delta == 0.0:
                assert torch.isnan(naive).all()  # inf * 0: the naive form breaks here


def test_optical_depth_is_clamped():
    weights, transmittance = render_weights_and_transmittance(torch.full((1, 3, 1), 1e30), torch.full((1, 3, 1), 1e6))
    assert float(transmittance[0, 1]) == 0.0 and float(weights[0, 0]) == 1.0
    assert TAU_MAX >= 100


def test_depth_at_fraction_matches_a_loop_and_nerfstudio_median_at_one_half():
    from nerfstudio.cameras.rays import Frustums, RaySamples
    from nerfstudio.model_components.renderers import DepthRenderer

    from tomato_nerf.model_components.rendering import depth_at_fraction

    generator = torch.Generator().manual_seed(4)
    starts = torch.sort(torch.rand(64, 24, 1, generator=generator) * 4.0, dim=-2).values
    ends = torch.cat([starts[:, 1:], starts[:, -1:] + 0.1], dim=-2)
    weights = render_weights(torch.rand(64, 24, 1, generator=generator) * 3.0, ends - starts)
    weights[:4] = 0.0  # rays that never reach any fraction: the last sample
    steps = 0.5 * (starts + ends)
    for fraction in (0.1, 0.25, 0.5, 0.9):
        depth = depth_at_fraction(weights, steps, fraction)
        for ray in range(64):
            total, pick = 0.0, steps.shape[1] - 1
            for i in range(steps.shape[1]):
                total += float(weights[ray, i, 0])
                if total >= fraction:
                    pick = i
                    break
            assert float(depth[ray, 0]) == pytest.approx(float(steps[ray, pick, 0]), abs=1e-6)
    samples = RaySamples(
        frustums=Frustums(origins=torch.zeros(64, 24, 3), directions=torch.ones(64, 24, 3), starts=starts, ends=ends,
                          pixel_area=torch.ones(64, 24, 1))
    )
    median = DepthRenderer(method="median")(weights, samples)
    assert torch.allclose(depth_at_fraction(weights, steps, 0.5), median)
    front, back = depth_at_fraction(weights, steps, 0.2), depth_at_fraction(weights, steps, 0.8)
    assert torch.all(front <= median) and torch.all(median <= back)
