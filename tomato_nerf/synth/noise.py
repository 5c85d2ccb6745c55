"""Solid (3D) procedural noise that numpy evaluates fast: a random sum of plane waves.

``n(p) = sum_k a_k sin(w_k . p + phi_k) / sqrt(sum_k a_k^2 / 2)``: random directions ``w_k / |w_k|``,
frequencies spread over octaves (``|w_k| = 2 pi f_0 lambda^o``, amplitude ``g^o``). A matrix product and one
``sin`` per wave, so it costs a BLAS call instead of the lattice gathers of Perlin/value noise. The output
has zero mean and unit variance; the texture is defined in 3D so it is identical from every view.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float


class WaveNoise:
    """Fractal noise with ``octaves`` bands starting at ``base_frequency`` cycles per unit length."""

    def __init__(
        self,
        rng: np.random.Generator,
        base_frequency: float,
        octaves: int = 4,
        waves_per_octave: int = 6,
        lacunarity: float = 2.0,
        gain: float = 0.55,
        dim: int = 3,
    ):
        directions = rng.normal(size=(octaves * waves_per_octave, dim))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        octave = np.repeat(np.arange(octaves), waves_per_octave)
        # Jitter each wave's frequency inside its octave so no two waves share a period.
        frequency = base_frequency * lacunarity ** (octave + rng.uniform(-0.35, 0.35, size=octave.shape))
        self.weights = (directions * (2.0 * np.pi * frequency)[:, None]).T.astype(np.float32)  # (dim, K)
        self.phases = rng.uniform(0.0, 2.0 * np.pi, size=octave.shape).astype(np.float32)
        amplitude = gain**octave
        self.amplitudes = (amplitude / np.sqrt(0.5 * np.sum(amplitude**2))).astype(np.float32)

    def __call__(self, points: Float[np.ndarray, "n dim"]) -> Float[np.ndarray, " n"]:
        waves = np.asarray(points, dtype=np.float32) @ self.weights
        waves += self.phases
        np.sin(waves, out=waves)
        return waves @ self.amplitudes


def smoothstep(edge0: float, edge1: float, x: np.ndarray) -> np.ndarray:
    """Hermite step ``3s^2 - 2s^3`` of ``s = clip((x - edge0) / (edge1 - edge0), 0, 1)``."""
    s = np.clip((x - edge0) / (edge1 - edge0), 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)
