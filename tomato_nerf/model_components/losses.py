"""Tomato-NeRF's loss terms (paper section III.C, eqs. (2)-(5)), as small pure functions.

Densities enter eqs. (4) and (5) as D = log(1 + sigma): the paper leaves D's scale open, and raw sigma
spans six orders of magnitude (0 in air, ~1e3-1e6 inside a fruit), so an MSE or a gradient norm on it
would be set by a handful of surface samples.
"""

from __future__ import annotations

from typing import Callable, Optional

import torch
from jaxtyping import Float
from torch import Tensor

SILHOUETTE_DEPTH_SHIFT = 1e-4
"""Added to the optical depth in the silhouette BCE: log(1 - exp(-tau)) is -inf at tau = 0. A shift (not a
clamp) keeps the gradient alive at tau = 0, bounded by ~1 / shift."""
ACCUMULATION_CEILING = 1.0 - 1e-7
"""accumulation_silhouette_loss scales a by this, so a = 1 maps to a finite tau (~16) with a finite gradient."""


def weighted_mse(
    pred: Float[Tensor, "n c"], target: Float[Tensor, "n c"], weight: Optional[Float[Tensor, "n 1"]] = None
) -> Tensor:
    """Eq. (2) with per-pixel weights: sum_i w_i |I_pred - I_gt|^2 / (C sum_i w_i) (plain mean when w is None).

    The weights are the paper's "RGB loss with augmented weights" (III.C): our multiscale pixel areas s^p.
    """
    squared = (pred - target) ** 2  # eq. (2)
    if weight is None:
        return squared.mean()
    return (squared * weight).sum() / (weight.sum() * squared.shape[-1]).clamp_min(1e-12)


def silhouette_loss(
    total_optical_depth: Float[Tensor, "n 1"], mask: Float[Tensor, "n 1"], weight: Optional[Float[Tensor, "n 1"]] = None
) -> Tensor:
    """Silhouette loss (paper III.C, eq. (3)) as a binary cross-entropy between accumulation and plant mask.

    Eq. (3) writes an MSE of silhouettes, (S_pred - S_gt)^2, while the paper's text calls the term a binary
    cross-entropy; we use the BCE: its gradient with respect to tau does not vanish where the accumulation
    saturates (an MSE on a = 1 - exp(-tau) has d/d tau = 2 (a - S) exp(-tau) -> 0 as tau grows, so an opaque
    floater in the background would never be pushed back).

    With accumulation a = 1 - exp(-tau) (tau = the ray's total optical depth through the plant) the BCE
    terms are exact and finite in log space:  log(1 - a) = -tau,  log(a) = log(-expm1(-tau)).
    No clamping of a is needed, so the gradient never vanishes at a = 0 or a = 1 (a clamped BCE has zero
    gradient exactly where it is most wrong); tau is shifted by SILHOUETTE_DEPTH_SHIFT to stay finite at 0.
    """
    tau = total_optical_depth + SILHOUETTE_DEPTH_SHIFT  # >= 0 by construction (optical_depth clamps)
    log_acc = torch.log(-torch.expm1(-tau))
    log_one_minus_acc = -tau
    bce = -(mask * log_acc + (1.0 - mask) * log_one_minus_acc)  # eq. (3), in its BCE form
    if weight is None:
        return bce.mean()
    return (bce * weight).sum() / weight.sum().clamp_min(1e-12)


def accumulation_silhouette_loss(
    accumulation: Float[Tensor, "n 1"], mask: Float[Tensor, "n 1"], weight: Optional[Float[Tensor, "n 1"]] = None
) -> Tensor:
    """Same BCE for a given accumulation a in [0, 1]: tau = -log1p(-c a), c = ACCUMULATION_CEILING.

    Scaling a (instead of clamping it below 1) keeps d tau / d a = c / (1 - c a) finite and non-zero at
    a = 1, so an opaque background pixel is still pushed back; a clamp has zero gradient there.
    """
    # clamp to [0, 1] in value only: torch's clamp has zero gradient AT its bounds, i.e. exactly at a = 0 and 1
    accumulation = accumulation + (accumulation.clamp(0.0, 1.0) - accumulation).detach()
    tau = -torch.log1p(-accumulation * ACCUMULATION_CEILING)
    return silhouette_loss(tau, mask, weight)


def density_mse_loss(predicted_density: Float[Tensor, "*bs 1"], truth_density: Float[Tensor, "*bs 1"]) -> Tensor:
    """Eq. (4): mean (D_pred - D_gt)^2, D = log(1 + sigma); the truth side is detached.

    D_gt ("truth-sampling density") is the main field's density at the final samples; D_pred the proposal
    network's density at the same points: it teaches the sampler where the surface is.
    """
    return torch.mean((torch.log1p(predicted_density) - torch.log1p(truth_density.detach())) ** 2)  # eq. (4)


def smoothness_loss(
    density_fn: Callable[[Tensor], Tensor], positions: Float[Tensor, "k 3"], step: float
) -> Tensor:
    """Eq. (5): mean_k ||grad D(x_k)||_2, by forward differences of D = log(1 + sigma) with spacing ``step``.

    grad D ~ ((D(x + h e_j) - D(x)) / h)_j. Four density evaluations per point; a constant field gives 0.
    """
    offsets = torch.eye(3, dtype=positions.dtype, device=positions.device) * step
    probes = torch.cat([positions[None], positions[None] + offsets[:, None, :]], dim=0)  # [4, k, 3]
    log_density = torch.log1p(density_fn(probes.reshape(-1, 3))).reshape(4, -1)
    gradient = (log_density[1:] - log_density[:1]) / step  # [3, k]
    return torch.sqrt((gradient**2).sum(dim=0) + 1e-12).mean()  # eq. (5)


def sparse_depth_loss(expected_depth: Float[Tensor, "m 1"], sfm_depth: Float[Tensor, "m 1"]) -> Tensor:
    """Not in the paper (DS-NeRF's idea): mean (t_expected - t_SfM)^2 over the M rays through SfM observations."""
    return torch.mean((expected_depth - sfm_depth) ** 2)
