"""Volume-rendering weights against a slow, obvious reference, and at the extremes."""

from __future__ import annotations

import math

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


def test_depth_at_fraction_is_exact_within_a_sample_and_brackets_nerfstudios_median():
    """Against a reference that cuts every sample into 2000 equal parts of the same density (the midpoint search on
    them converges to the exact crossing), on random rays; a ray that never gets there ends at its last sample."""
    from nerfstudio.cameras.rays import Frustums, RaySamples
    from nerfstudio.model_components.renderers import DepthRenderer

    from tomato_nerf.model_components.rendering import depth_at_fraction, optical_depth

    generator = torch.Generator().manual_seed(4)
    starts = torch.sort(torch.rand(32, 12, 1, generator=generator, dtype=torch.float64) * 4.0, dim=-2).values
    ends = torch.cat([starts[:, 1:], starts[:, -1:] + 0.1], dim=-2)
    densities = torch.rand(32, 12, 1, generator=generator, dtype=torch.float64) * 3.0
    densities[:4] = 0.0  # rays that never reach any fraction
    tau = optical_depth(densities, ends - starts)
    parts = 2000
    fine_tau = (tau / parts).repeat_interleave(parts, dim=-2)
    offsets = (torch.arange(parts, dtype=torch.float64) + 1.0) / parts
    fine_ends = (starts + (ends - starts) * offsets.view(1, 1, parts)).reshape(32, -1, 1)
    for fraction in (0.1, 0.25, 0.5, 0.9):
        depth = depth_at_fraction(tau, starts, ends, fraction)
        crossing = torch.searchsorted(torch.cumsum(fine_tau[..., 0], -1), torch.full((32, 1), -math.log1p(-fraction), dtype=torch.float64))
        reference = torch.gather(fine_ends[..., 0], -1, crossing.clamp(max=fine_ends.shape[1] - 1))
        reached = crossing[:, 0] < fine_ends.shape[1]
        assert torch.allclose(depth[reached], reference[reached], atol=4.0 / parts)
        assert torch.all(depth[:4] == ends[:4, -1])
    weights = render_weights(densities, ends - starts)
    samples = RaySamples(frustums=Frustums(origins=torch.zeros(32, 12, 3), directions=torch.ones(32, 12, 3), starts=starts,
                                           ends=ends, pixel_area=torch.ones(32, 12, 1)))
    median = DepthRenderer(method="median")(weights, samples)
    index = torch.searchsorted(starts[..., 0].contiguous(), median, side="right") - 1  # the median's sample
    exact = depth_at_fraction(tau, starts, ends, 0.5)
    opaque = weights.sum(dim=-2)[:, 0] > 0.5
    sample_start, sample_end = torch.gather(starts[..., 0], -1, index), torch.gather(ends[..., 0], -1, index)
    assert torch.all((exact >= sample_start - 1e-9)[opaque] & (exact <= sample_end + 1e-9)[opaque])


def test_depth_at_fraction_in_a_uniform_medium_and_at_the_extremes():
    """Constant density sigma from s0: C(t) = sigma (t - s0), so t = s0 - log1p(-f) / sigma; an infinitely dense
    sample puts the surface at its front; fraction 0 / 1 are clamped (no log(0))."""
    from tomato_nerf.model_components.rendering import depth_at_fraction, optical_depth

    starts = torch.linspace(1.0, 3.0, 41, dtype=torch.float64)[:-1].view(1, 40, 1)
    ends = starts + 0.05
    sigma = 2.0
    tau = optical_depth(torch.full_like(starts, sigma), ends - starts)
    for fraction in (0.05, 0.25, 0.5, 0.95):
        assert float(depth_at_fraction(tau, starts, ends, fraction)) == pytest.approx(1.0 - math.log1p(-fraction) / sigma, abs=1e-9)
    wall = optical_depth(torch.where(starts >= 2.0, torch.full_like(starts, float("inf")), torch.zeros_like(starts)), ends - starts)
    assert float(depth_at_fraction(wall, starts, ends, 0.25)) == pytest.approx(2.0, abs=1e-5)  # tau clamped at TAU_MAX
    for fraction in (0.0, 1.0):
        assert torch.isfinite(depth_at_fraction(tau, starts, ends, fraction)).all()
