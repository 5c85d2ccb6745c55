"""Loss terms on hand-made inputs with known answers (paper eqs. (2)-(5))."""

from __future__ import annotations

import math

import torch

from tomato_nerf.model_components.losses import (
    accumulation_silhouette_loss,
    density_mse_loss,
    silhouette_loss,
    smoothness_loss,
    sparse_depth_loss,
    weighted_mse,
)


def test_silhouette_of_a_perfect_prediction_is_near_zero_and_of_an_inverted_one_large():
    mask = torch.tensor([[1.0], [0.0], [1.0], [0.0]])
    opaque, empty = 30.0, 0.0  # optical depth: accumulation 1 - exp(-30) ~ 1, and 0
    perfect = torch.where(mask > 0, torch.tensor(opaque), torch.tensor(empty))
    inverted = torch.where(mask > 0, torch.tensor(empty), torch.tensor(opaque))
    assert float(silhouette_loss(perfect, mask)) < 1e-4
    assert float(silhouette_loss(inverted, mask)) > 5.0


def test_silhouette_is_finite_with_gradient_at_accumulation_exactly_zero_and_one():
    mask = torch.tensor([[1.0], [0.0]])
    tau = torch.tensor([[0.0], [1e4]], requires_grad=True)  # accumulation exactly 0 (plant) and 1 (background)
    loss = silhouette_loss(tau, mask)
    loss.backward()
    assert torch.isfinite(loss) and torch.isfinite(tau.grad).all()
    assert float(tau.grad[0]) < 0 and float(tau.grad[1]) > 0  # both pushed the right way
    # a clamped-accumulation BCE has no gradient exactly there
    accumulation = torch.tensor([[0.0], [1.0]], requires_grad=True)
    clamped = accumulation.clamp(1e-6, 1 - 1e-6)
    naive = -(mask * torch.log(clamped) + (1 - mask) * torch.log(1 - clamped)).mean()
    naive.backward()
    assert float(accumulation.grad.abs().sum()) == 0.0


def test_silhouette_from_accumulation_matches_the_optical_depth_form():
    accumulation = torch.tensor([[0.2], [0.7], [0.95]])
    mask = torch.tensor([[0.0], [1.0], [1.0]])
    expected = -(mask * torch.log(accumulation) + (1 - mask) * torch.log(1 - accumulation)).mean()
    assert torch.allclose(accumulation_silhouette_loss(accumulation, mask), expected, atol=1e-3)  # shift: 1e-4


def test_weighted_mse_uses_the_pixel_weights():
    pred = torch.tensor([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    target = torch.zeros(2, 3)
    assert math.isclose(float(weighted_mse(pred, target)), 0.5)
    assert math.isclose(float(weighted_mse(pred, target, torch.tensor([[1.0], [3.0]]))), 0.75)


def test_density_loss_is_zero_for_equal_densities_and_detaches_the_truth():
    truth = torch.tensor([[0.0], [5.0], [300.0]], requires_grad=True)
    pred = truth.detach().clone().requires_grad_(True)
    assert float(density_mse_loss(pred, truth)) == 0.0
    density_mse_loss(pred * 2, truth).backward()
    assert truth.grad is None and pred.grad is not None


def test_smoothness_of_a_constant_field_is_zero_and_of_a_ramp_its_slope():
    points = torch.rand(64, 3)
    assert float(smoothness_loss(lambda x: torch.full_like(x[..., :1], 7.0), points, 1e-3)) < 1e-5
    # log(1 + sigma) = 2 x  ->  |grad| = 2
    ramp = lambda x: torch.expm1(2.0 * x[..., :1])  # noqa: E731
    assert abs(float(smoothness_loss(ramp, points, 1e-3)) - 2.0) < 1e-2


def test_sparse_depth_loss_is_the_mean_squared_depth_error_over_the_depth_rays():
    """Catches a sum instead of a mean (the term would grow with sfm_depth_rays_per_batch) or a missing square."""
    depth = torch.tensor([[1.0], [2.0], [5.0]])
    sfm = torch.tensor([[1.5], [2.0], [4.0]])
    assert math.isclose(float(sparse_depth_loss(depth, sfm)), (0.25 + 0.0 + 1.0) / 3, rel_tol=1e-6)
