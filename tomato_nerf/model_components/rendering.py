"""Volume-rendering weights in numerically safe form (NeRF eqs. (2)-(4), citrus study eqs. (2)-(4)).

    tau_i   = clamp(sigma_i * delta_i, 0, TAU_MAX)        optical depth of sample i
    alpha_i = -expm1(-tau_i)                              (= 1 - exp(-tau_i), exact for tiny tau)
    T_i     = exp(-sum_{j<i} tau_j)                       exclusive cumulative sum, in log space
    w_i     = T_i * alpha_i

The naive forms break at the extremes: ``1 - exp(-tau)`` rounds to 0 for tau < 6e-8 in float32 (so a
faint medium gets zero weight and zero gradient), ``cumprod(1 - alpha)`` underflows and its gradient
divides by ``1 - alpha`` (inf at alpha = 1), and ``inf * 0`` (infinite density, zero spacing) is NaN.
"""

from __future__ import annotations

from typing import Tuple

import torch
from jaxtyping import Float
from torch import Tensor

TAU_MAX = 1e4
"""Optical depth beyond which a sample is opaque to float precision (exp(-1e4) == 0)."""


def optical_depth(
    densities: Float[Tensor, "*bs num_samples 1"], deltas: Float[Tensor, "*bs num_samples 1"]
) -> Float[Tensor, "*bs num_samples 1"]:
    """tau = sigma * delta, with NaN from ``inf * 0`` mapped to 0 and the result clamped to [0, TAU_MAX].

    Negative sigma or delta (near > far) count as 0. The bounds are applied with ``torch.where``, not
    ``clamp``: torch's clamp has zero gradient AT its bounds, which would zero d tau / d sigma = delta at
    exactly sigma = 0 (an empty sample that should be allowed to fill).
    """
    zero = densities.new_zeros(())
    sigma = torch.where(densities >= 0, densities, zero)
    delta = torch.where(deltas >= 0, deltas, zero)
    tau = torch.nan_to_num(sigma * delta, nan=0.0, posinf=TAU_MAX)
    return torch.where(tau < TAU_MAX, tau, torch.full_like(tau, TAU_MAX))


def render_weights_and_transmittance(
    densities: Float[Tensor, "*bs num_samples 1"], deltas: Float[Tensor, "*bs num_samples 1"]
) -> Tuple[Float[Tensor, "*bs num_samples 1"], Float[Tensor, "*bs num_samples 1"]]:
    """Weights w_i = T_i * alpha_i and transmittance T_i (see module docstring)."""
    tau = optical_depth(densities, deltas)
    alphas = -torch.expm1(-tau)
    # exclusive cumsum sum_{j<i} tau_j, built by shifting (not cumsum - tau, which cancels badly)
    tau_before = torch.cat([torch.zeros_like(tau[..., :1, :]), torch.cumsum(tau[..., :-1, :], dim=-2)], dim=-2)
    transmittance = torch.exp(-tau_before)
    return alphas * transmittance, transmittance


def render_weights(
    densities: Float[Tensor, "*bs num_samples 1"], deltas: Float[Tensor, "*bs num_samples 1"]
) -> Float[Tensor, "*bs num_samples 1"]:
    """Weights w_i = T_i * alpha_i of each sample along each ray."""
    return render_weights_and_transmittance(densities, deltas)[0]
