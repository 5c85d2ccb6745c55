"""Principal curvatures of a cloud from its normals: the shape operator fitted over each point's neighbours.

For a point p with unit normal n and a neighbour q with normal m, the normal changes across the surface as
``m - n ~ K (q - p)`` (both projected onto p's tangent plane), with K the symmetric 2 x 2 shape operator. K is
fitted by least squares over the ``neighbours`` nearest points; its eigenvalues are the principal curvatures
k1 >= k2 (1 / metres when the cloud is metric). Normals pointing out of a convex surface give positive
curvatures: a sphere of radius r has k1 = k2 = 1 / r, a flat leaf k1 ~ k2 ~ 0, a stem of radius s k1 = 1 / s,
k2 ~ 0. The model's normals (ns-export's, from the density gradient) are what this reads.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float


def principal_curvatures(
    points: Float[np.ndarray, "n 3"], normals: Float[np.ndarray, "n 3"], neighbours: int = 16, chunk: int = 50_000
) -> tuple[Float[np.ndarray, " n"], Float[np.ndarray, " n"]]:
    """(k1, k2), k1 >= k2, of every point (NaN where the normals are not unit vectors or too few neighbours).
    Points are taken ``chunk`` at a time (memory ~ chunk x neighbours x 200 bytes, ~320 MB at the defaults)."""
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    valid = (length[:, 0] > 0.5) & np.isfinite(length[:, 0])
    normals = normals / np.maximum(length, 1e-12)
    k = min(neighbours + 1, len(points))
    k1 = np.full(len(points), np.nan)
    k2 = np.full(len(points), np.nan)
    if k < 4:
        return k1, k2
    tree = cKDTree(points)
    for start in range(0, len(points), chunk):
        rows = slice(start, min(start + chunk, len(points)))
        _, index = tree.query(points[rows], k=k)
        k1[rows], k2[rows] = _shape_operator_eigenvalues(points, normals, index, valid[rows], rows)
    return k1, k2


def _shape_operator_eigenvalues(points: np.ndarray, normals: np.ndarray, index: np.ndarray, valid: np.ndarray,
                                rows: slice) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues of the least-squares shape operator of the points ``rows`` (``index``: their neighbours, self
    first)."""
    own, own_normals = points[rows], normals[rows]
    count = len(own)
    # a tangent basis (u, v) per point, orthogonal to its normal
    helper = np.where(np.abs(own_normals[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    u = np.cross(own_normals, helper)
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
    v = np.cross(own_normals, u)
    dp = points[index[:, 1:]] - own[:, None, :]  # (n, k-1, 3)
    dn = normals[index[:, 1:]] - own_normals[:, None, :]
    au, av = np.einsum("nkc,nc->nk", dp, u), np.einsum("nkc,nc->nk", dp, v)
    bu, bv = np.einsum("nkc,nc->nk", dn, u), np.einsum("nkc,nc->nk", dn, v)
    # symmetric K = [[e, f], [f, g]]: b_u = e a_u + f a_v, b_v = f a_u + g a_v -> normal equations in (e, f, g)
    m = np.zeros((count, 3, 3))
    m[:, 0, 0] = (au * au).sum(1)
    m[:, 0, 1] = m[:, 1, 0] = (au * av).sum(1)
    m[:, 1, 1] = (av * av).sum(1) + (au * au).sum(1)
    m[:, 1, 2] = m[:, 2, 1] = (au * av).sum(1)
    m[:, 2, 2] = (av * av).sum(1)
    rhs = np.stack([(au * bu).sum(1), (av * bu).sum(1) + (au * bv).sum(1), (av * bv).sum(1)], axis=1)
    solvable = valid & (np.linalg.det(m) > 1e-30)
    efg = np.zeros((count, 3))
    efg[solvable] = np.linalg.solve(m[solvable], rhs[solvable][..., None])[..., 0]
    e, f, g = efg.T
    mean, half_gap = (e + g) / 2, np.sqrt(((e - g) / 2) ** 2 + f**2)
    return np.where(solvable, mean + half_gap, np.nan), np.where(solvable, mean - half_gap, np.nan)
