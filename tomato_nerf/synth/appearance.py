"""Optional view- and frame-dependent appearance (``--specular``, ``--exposure-drift``), off by default.

- Specular highlights on fruit: Blinn-Phong ``k_s max(n . h, 0)^p`` with ``h = (l + v) / |l + v|`` (sun ``l``,
  towards the eye ``v``), shadowed like the diffuse term; it moves over the fruit as the camera moves.
- Exposure / white-balance drift of a phone's auto-exposure: frame ``k`` is multiplied in linear light by
  ``2^(e_k) * w_k``, with ``e_k`` a slow sinusoid (0.25 stops) plus 0.08 stops of noise and ``w_k`` a
  per-channel gain of 1 +- 4% (green fixed at 1).
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

SPECULAR_STRENGTH, SPECULAR_POWER = 0.6, 60.0


def specular(normals: Float[np.ndarray, "n 3"], directions: Float[np.ndarray, "n 3"], sun: np.ndarray) -> Float[np.ndarray, " n"]:
    """Blinn-Phong highlight for rays ``directions`` (camera to point) hitting surfaces with ``normals``."""
    half = sun[None, :] - directions
    half /= np.maximum(np.linalg.norm(half, axis=1, keepdims=True), 1e-12)  # 0 where the view is the sun's: no highlight
    facing = (normals @ sun > 0.0) & (np.einsum("ij,ij->i", normals, directions) < 0.0)
    return np.where(facing, SPECULAR_STRENGTH * np.maximum(np.einsum("ij,ij->i", normals, half), 0.0) ** SPECULAR_POWER, 0.0)


def exposure_gains(seed: int, views: int) -> Float[np.ndarray, "views 3"]:
    """Linear RGB gain of every frame (exposure times white balance); the same for the same seed."""
    rng = np.random.default_rng([seed, 14])
    k = np.arange(views)
    stops = 0.25 * np.sin(2 * np.pi * (2.0 * k / max(views, 1)) + rng.uniform(0, 2 * np.pi)) + rng.normal(0.0, 0.08, views)
    balance = 1.0 + rng.uniform(-0.04, 0.04, (views, 3))
    balance[:, 1] = 1.0
    return (2.0**stops)[:, None] * balance
