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
    points: Float[np.ndarray, "n 3"], normals: Float[np.ndarray, "n 3"], neighbours: int = 16
) -> tuple[Float[np.ndarray, " n"], Float[np.ndarray, " n"]]:
    """(k1, k2), k1 >= k2, of every point (NaN where the normals are not unit vectors or too few neighbours)."""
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
    _, index = cKDTree(points).query(points, k=k)
    # a tangent basis (u, v) per point, orthogonal to its normal
    helper = np.where(np.abs(normals[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    u = np.cross(normals, helper)
    u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-12)
    v = np.cross(normals, u)
    dp = points[index[:, 1:]] - points[:, None, :]  # (n, k-1, 3)
    dn = normals[index[:, 1:]] - normals[:, None, :]
    a = np.stack([np.einsum("nkc,nc->nk", dp, u), np.einsum("nkc,nc->nk", dp, v)], axis=-1)  # (n, k-1, 2)
    b = np.stack([np.einsum("nkc,nc->nk", dn, u), np.einsum("nkc,nc->nk", dn, v)], axis=-1)
    # symmetric K = [[e, f], [f, g]]: b_u = e a_u + f a_v, b_v = f a_u + g a_v -> normal equations in (e, f, g)
    au, av, bu, bv = a[..., 0], a[..., 1], b[..., 0], b[..., 1]
    m = np.zeros((len(points), 3, 3))
    m[:, 0, 0] = (au * au).sum(1)
    m[:, 0, 1] = m[:, 1, 0] = (au * av).sum(1)
    m[:, 1, 1] = (av * av).sum(1) + (au * au).sum(1)
    m[:, 1, 2] = m[:, 2, 1] = (au * av).sum(1)
    m[:, 2, 2] = (av * av).sum(1)
    rhs = np.stack([(au * bu).sum(1), (av * bu).sum(1) + (au * bv).sum(1), (av * bv).sum(1)], axis=1)
    solvable = valid & (np.linalg.det(m) > 1e-30)
    efg = np.zeros((len(points), 3))
    efg[solvable] = np.linalg.solve(m[solvable], rhs[solvable][..., None])[..., 0]
    e, f, g = efg.T
    mean, half_gap = (e + g) / 2, np.sqrt(((e - g) / 2) ** 2 + f**2)
    k1[solvable], k2[solvable] = (mean + half_gap)[solvable], (mean - half_gap)[solvable]
    return k1, k2
