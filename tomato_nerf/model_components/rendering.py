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

import math
from typing import Tuple

import torch
from jaxtyping import Bool, Float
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


def composite_plant_in_background(
    background_tau: Float[Tensor, "*bs num_samples 1"],
    background_rgb: Float[Tensor, "*bs num_samples 3"],
    behind_plant: Bool[Tensor, "*bs num_samples 1"],
    plant_tau: Float[Tensor, "*bs 1"],
    plant_rgb: Float[Tensor, "*bs 3"],
) -> Tuple[Float[Tensor, "*bs 3"], Float[Tensor, "*bs num_samples 1"], Float[Tensor, "*bs 1"], Float[Tensor, "*bs 1"]]:
    """The plant box as one slab on a background ray: (rgb, background weights, T at the slab, T left).

    The plant's samples all lie in its box, where the background has no density, so merging the two
    sample lists in depth order equals inserting the plant's total optical depth tau_p between the
    background samples in front of the box (F) and behind it (B):

        w_i   = exp(-(sum_{j<i} tau_j + [i in B] tau_p)) * -expm1(-tau_i)     background sample weights
        T_p   = exp(-sum_{i in F} tau_i)                                       light reaching the box
        rgb   = sum_i w_i c_i + T_p * plant_rgb                               plant_rgb = sum_k w_k c_k (box-local)
        T_end = exp(-(sum_i tau_i + tau_p))                                    left for what lies beyond (the sky)

    Every exponent is a sum of non-negative optical depths (log-space transmittance: no cumprod).
    """
    tau = background_tau
    tau_before = torch.cat([torch.zeros_like(tau[..., :1, :]), torch.cumsum(tau[..., :-1, :], dim=-2)], dim=-2)
    tau_before = tau_before + behind_plant.to(tau) * plant_tau[..., None, :]
    weights = torch.exp(-tau_before) * -torch.expm1(-tau)
    in_front = torch.sum(tau * (~behind_plant).to(tau), dim=-2)
    plant_transmittance = torch.exp(-in_front)
    rgb = torch.sum(weights * background_rgb, dim=-2) + plant_transmittance * plant_rgb
    residual = torch.exp(-(torch.sum(tau, dim=-2) + plant_tau))
    return rgb, weights, plant_transmittance, residual


def depth_at_fraction(
    tau: Float[Tensor, "*bs num_samples 1"],
    starts: Float[Tensor, "*bs num_samples 1"],
    ends: Float[Tensor, "*bs num_samples 1"],
    fraction: float,
) -> Float[Tensor, "*bs 1"]:
    """Distance at which a ray's accumulated weight ``1 - exp(-C(t))`` reaches ``fraction``, C(t) the optical depth
    from the ray's start: C reaches ``c* = -log1p(-fraction)`` in the first sample i with C_i >= c*, and within it
    (density constant over [s_i, e_i], volume rendering's own assumption) at

        t = s_i + (c* - C_{i-1}) / tau_i * (e_i - s_i)                 C_i = sum_{j<=i} tau_j

    exact, where the sample's midpoint (nerfstudio's median depth picks it) is off by up to half a sample: inside an
    opaque surface sample the weight is all near its front. A ray that never gets there: its last sample's end.
    ``fraction = 0.5`` is the median depth; a smaller one is nearer the front of a soft surface."""
    target = -math.log1p(-min(max(fraction, 1e-6), 1.0 - 1e-6))
    tau = tau[..., 0]
    cumulative = torch.cumsum(tau, dim=-1)
    index = torch.searchsorted(cumulative.contiguous(), torch.full_like(cumulative[..., :1], target), side="left")
    reached = index < tau.shape[-1]
    index = index.clamp(max=tau.shape[-1] - 1)
    tau_i = torch.gather(tau, -1, index)
    before = torch.gather(cumulative, -1, index) - tau_i
    share = ((target - before) / tau_i.clamp_min(1e-12)).clamp(0.0, 1.0)
    start_i, end_i = torch.gather(starts[..., 0], -1, index), torch.gather(ends[..., 0], -1, index)
    return torch.where(reached, start_i + share * (end_i - start_i), ends[..., -1, :])
