"""Synthetic clouds for the comparison tests (dense surfaces with known nearest-neighbour distances)."""

from __future__ import annotations

import numpy as np
import pytest


def plane_grid(half_size: float = 0.5, spacing: float = 0.005) -> np.ndarray:
    """Regular grid on the z = 0 plane, |x|, |y| <= half_size."""
    axis = np.arange(-half_size, half_size + 1e-12, spacing)
    x, y = np.meshgrid(axis, axis, indexing="ij")
    return np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)


def sphere_surface(n: int, radius: float, centre, rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return np.asarray(centre) + radius * v / np.linalg.norm(v, axis=1, keepdims=True)


def tomato_like(n: int = 12_000, seed: int = 0) -> np.ndarray:
    """An asymmetric 'plant': big fruit, small fruit, and a stem (distinct principal axes, no symmetry)."""
    rng = np.random.default_rng(seed)
    n_big, n_small = int(0.55 * n), int(0.25 * n)
    n_stem = n - n_big - n_small
    big = sphere_surface(n_big, 0.30, (0.0, 0.0, 0.0), rng) * np.array([1.0, 1.0, 0.8])
    small = sphere_surface(n_small, 0.15, (0.42, 0.18, 0.05), rng)
    t = rng.uniform(0.0, 1.0, n_stem)
    angle = rng.uniform(0.0, 2 * np.pi, n_stem)
    stem = np.stack([-0.1 + 0.03 * np.cos(angle), 0.05 + 0.03 * np.sin(angle), 0.2 + 0.5 * t], axis=1)
    return np.concatenate([big, small, stem])


def rotation_matrix(axis, angle_deg: float) -> np.ndarray:
    """Rodrigues' formula."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.radians(angle_deg)
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


@pytest.fixture(scope="session")
def tomato_cloud() -> np.ndarray:
    return tomato_like()


@pytest.fixture(scope="session")
def plane_cloud() -> np.ndarray:
    return plane_grid()


def write_ply(path, points: np.ndarray) -> None:
    """ASCII PLY with xyz only (writes NaN as 'nan', which open3d parses)."""
    header = f"ply\nformat ascii 1.0\nelement vertex {len(points)}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
    body = "".join(f"{x} {y} {z}\n" for x, y, z in points)
    path.write_text(header + body)
