"""SfM cameras as arrays (what the pose checks read), the point they look at, and how well two sets agree.

``common_point``: ``p = argmin sum_i |(I - d_i d_i^T)(p - c_i)|^2`` over centres ``c_i`` and unit axes ``d_i``,
regularised towards ``p0 = mean(c) + depth * mean(d)`` (see :mod:`tomato_nerf.capture.pose_checks`).
``pose_agreement``: the share of two sets' common views whose poses agree after a similarity alignment
(Umeyama 1991) of the centres.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional, Sequence, Tuple

import numpy as np
from jaxtyping import Float

DEFAULT_HALF_FOV_DEG = 30.0
"""Half field of view used when no intrinsics are given."""
PRIOR_WEIGHT = 1e-3
"""eps of the regularised common-point solve: negligible when the axes cross (orbit: eigenvalues of A / n
~0.5-1), decisive along the mean axis when they are parallel (eigenvalue ~ sin^2 of the axes' spread)."""
AGREE_ROTATION_DEG = 1.0
AGREE_POSITION_FRACTION = 0.01
MIN_AGREEMENT = 0.9
"""Two mappings of one capture's matches are the same poses when this share of their common views agree within
``AGREE_ROTATION_DEG`` and ``AGREE_POSITION_FRACTION`` of the orbit radius (issue 13's accuracy, ~90 % of views)."""


@dataclass
class CameraSet:
    """Camera centres and viewing axes in frame order, optional intrinsics and points."""

    centres: Float[np.ndarray, "n 3"]
    axes: Float[np.ndarray, "n 3"]
    """Unit viewing directions (the optical axis, pointing into the scene)."""
    rotations: Float[np.ndarray, "n 3 3"]
    """Camera-to-world rotations (any fixed camera axis convention)."""
    order: Optional[np.ndarray] = None
    """Index of each camera in the capture order (gaps: frames without a pose); None: 0..n-1."""
    half_fov_deg: float = DEFAULT_HALF_FOV_DEG
    """Half of the smaller field of view (horizontal / vertical)."""
    points: Optional[Float[np.ndarray, "m 3"]] = None
    track_lengths: Optional[np.ndarray] = None
    """Number of views that see each point (None: unknown, the point checks are skipped)."""

    @classmethod
    def from_c2w(
        cls,
        c2w: Float[np.ndarray, "n 4 4"],
        convention: str = "opengl",
        width: Optional[float] = None,
        height: Optional[float] = None,
        fx: Optional[float] = None,
        fy: Optional[float] = None,
        points: Optional[np.ndarray] = None,
        track_lengths: Optional[np.ndarray] = None,
        order: Optional[np.ndarray] = None,
    ) -> "CameraSet":
        """From camera-to-world matrices: ``opengl`` (nerfstudio: looking down -z) or ``opencv`` (COLMAP: +z)."""
        c2w = np.asarray(c2w, dtype=float)
        sign = -1.0 if convention == "opengl" else 1.0
        axes = sign * c2w[:, :3, 2]
        half_fov = DEFAULT_HALF_FOV_DEG
        if width and height and fx and fy:
            half_fov = float(np.degrees(min(np.arctan(0.5 * width / fx), np.arctan(0.5 * height / fy))))
        return cls(
            centres=c2w[:, :3, 3],
            axes=axes / np.linalg.norm(axes, axis=1, keepdims=True),
            rotations=c2w[:, :3, :3],
            order=None if order is None else np.asarray(order),
            half_fov_deg=half_fov,
            points=None if points is None else np.asarray(points, dtype=float),
            track_lengths=None if track_lengths is None else np.asarray(track_lengths),
        )

    @classmethod
    def from_reconstruction(cls, reconstruction: Any, names: Optional[Sequence[str]] = None) -> "CameraSet":
        """A pycolmap Reconstruction; ``names``: the frames in capture order (the order of the cameras)."""
        images = [image for image in reconstruction.images.values() if image.has_pose]
        position = {name: index for index, name in enumerate(names)} if names is not None else None
        if position is not None:
            images = sorted((image for image in images if image.name in position), key=lambda im: position[im.name])
        else:
            images = sorted(images, key=lambda im: im.name)
        c2w = np.zeros((len(images), 4, 4))
        for k, image in enumerate(images):
            c2w[k] = np.linalg.inv(np.vstack([image.cam_from_world().matrix(), [0, 0, 0, 1]]))
        order = np.array([position[im.name] for im in images]) if position is not None else None
        points = reconstruction.points3D
        xyz = np.array([p.xyz for p in points.values()], dtype=float).reshape(-1, 3)
        tracks = np.array([p.track.length() for p in points.values()], dtype=int)
        camera = reconstruction.cameras[images[0].camera_id] if images else None
        kwargs = {}
        if camera is not None:
            kwargs = dict(width=camera.width, height=camera.height, fx=camera.focal_length_x, fy=camera.focal_length_y)
        return cls.from_c2w(c2w, "opencv", points=xyz, track_lengths=tracks, order=order, **kwargs)


def common_point(cameras: CameraSet) -> np.ndarray:
    """The least-squares point nearest to every optical axis, regularised towards ``p0`` (module docstring)."""
    c, d = cameras.centres, cameras.axes
    n = len(c)
    projectors = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
    a = projectors.sum(0)
    b = np.einsum("nij,nj->i", projectors, c)
    mean_axis = d.mean(0)
    mean_axis = mean_axis / max(np.linalg.norm(mean_axis), 1e-12)
    depth = _median_point_depth(cameras)
    if depth is None:
        depth = 2.0 * max(float(np.linalg.norm(c - c.mean(0), axis=1).max()), 1e-9)
    prior = c.mean(0) + depth * mean_axis
    return np.linalg.solve(a + PRIOR_WEIGHT * n * np.eye(3), b + PRIOR_WEIGHT * n * prior)


def _median_point_depth(cameras: CameraSet) -> Optional[float]:
    """Median over cameras of the median depth of the (subsampled) points in front of each camera."""
    if cameras.points is None or len(cameras.points) < 10:
        return None
    points = cameras.points[:: max(1, len(cameras.points) // 2000)]
    depths = np.einsum("nmk,nk->nm", points[None] - cameras.centres[:, None], cameras.axes)
    per_camera = [np.median(row[row > 0]) for row in depths if (row > 0).any()]
    return float(np.median(per_camera)) if per_camera else None


def aligned_pose_errors(
    estimated: Float[np.ndarray, "n 4 4"], true: Float[np.ndarray, "n 4 4"]
) -> Tuple[Float[np.ndarray, " n"], Float[np.ndarray, " n"]]:
    """(rotation error in degrees, centre distance) per view after aligning the estimated camera centres to
    the true ones by a similarity (Umeyama 1991, scikit-image's ``SimilarityTransform``).

    Both are (n, 4, 4) camera-to-world in the same axis convention; rotations are compared as
    R_true^T (R_align R_est), so a constant world rotation does not count as error.
    """
    from scipy.spatial.transform import Rotation
    from skimage.transform import SimilarityTransform

    similarity = SimilarityTransform.from_estimate(estimated[:, :3, 3], true[:, :3, 3])
    scaled_rotation, translation = similarity.params[:3, :3], similarity.params[:3, 3]
    centres = estimated[:, :3, 3] @ scaled_rotation.T + translation
    relative = np.swapaxes(true[:, :3, :3], -1, -2) @ (scaled_rotation / similarity.scale) @ estimated[:, :3, :3]
    rotation_deg = np.degrees(Rotation.from_matrix(relative).magnitude())
    return rotation_deg, np.linalg.norm(centres - true[:, :3, 3], axis=-1)


def pose_agreement(first: CameraSet, second: CameraSet, max_rotation_deg: float = AGREE_ROTATION_DEG,
                   max_position_fraction: float = AGREE_POSITION_FRACTION) -> Tuple[float, int]:
    """(share of the views both registered whose poses agree within ``max_rotation_deg`` and ``max_position_fraction`` of
    the radius, number of such views), after a similarity alignment of ``first``'s centres onto ``second``'s
    (:func:`aligned_pose_errors`); the radius is ``second``'s median distance from its cameras to their common
    point. Both need ``order``."""
    common, in_first, in_second = np.intersect1d(first.order, second.order, return_indices=True)
    if len(common) < 3:
        return 0.0, len(common)

    def c2w(cameras: CameraSet, index: np.ndarray) -> np.ndarray:
        matrices = np.tile(np.eye(4), (len(index), 1, 1))
        matrices[:, :3, :3], matrices[:, :3, 3] = cameras.rotations[index], cameras.centres[index]
        return matrices

    rotation_deg, distance = aligned_pose_errors(c2w(first, in_first), c2w(second, in_second))
    radius = float(np.median(np.linalg.norm(second.centres - common_point(second), axis=1)))
    agree = (rotation_deg < max_rotation_deg) & (distance < max_position_fraction * max(radius, 1e-12))
    return float(agree.mean()), len(common)
