"""Pixels seen in several posed frames -> 3-D points, in the frame and units of ``transforms.json``.

Conventions (the traps): ``transforms.json`` holds nerfstudio's camera-to-world matrices with OpenGL camera
axes (x right, y up, z backwards); OpenCV's and COLMAP's cameras look down +z with y down, so
``c2w_opencv = c2w_opengl @ diag(1, -1, -1, 1)``. Its intrinsics (``fl_x, fl_y, cx, cy`` and OPENCV
distortion ``k1, k2, p1, p2``, top level or per frame) are COLMAP's, whose pixel (row i, column j) spans
[j, j+1) x [i, i+1); OpenCV's detectors put pixel centres at integers, so a detected point (u, v) is
(u + 0.5, v + 0.5) in COLMAP's convention (:data:`OPENCV_TO_COLMAP_PX`).

Triangulation is the linear n-view DLT (Hartley & Zisserman, Multiple View Geometry, 12.2) on undistorted,
normalised image coordinates x = K^-1 u: each view adds the rows x P_3 - P_1 and y P_3 - P_2 of A, and X is
the right singular vector of A with the smallest singular value. Normalised coordinates keep A well
conditioned without Hartley's rescaling.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, Sequence

import cv2
import numpy as np
from jaxtyping import Float

OPENCV_TO_COLMAP_PX = 0.5
"""Add to an OpenCV pixel coordinate (centres at integers) to get COLMAP's (centres at +0.5)."""

OPENGL_TO_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass
class FrameCamera:
    """One posed frame of ``transforms.json``, ready for OpenCV."""

    name: str
    intrinsics: Float[np.ndarray, "3 3"]
    """K in COLMAP's pixel convention."""
    distortion: Float[np.ndarray, "4"]
    """OpenCV's (k1, k2, p1, p2)."""
    cam_from_world: Float[np.ndarray, "3 4"]
    """[R | t] with OpenCV camera axes: x_cam = R X + t."""

    @property
    def centre(self) -> Float[np.ndarray, "3"]:
        rotation, translation = self.cam_from_world[:, :3], self.cam_from_world[:, 3]
        return -rotation.T @ translation

    def normalised(self, pixels: Float[np.ndarray, "n 2"]) -> Float[np.ndarray, "n 2"]:
        """Undistorted normalised coordinates (x/z, y/z) of COLMAP-convention pixels."""
        points = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
        return cv2.undistortPoints(points, self.intrinsics, self.distortion).reshape(-1, 2)

    def project(self, points: Float[np.ndarray, "n 3"]) -> Float[np.ndarray, "n 2"]:
        """COLMAP-convention pixels of world points (with distortion)."""
        rotation, translation = self.cam_from_world[:, :3], self.cam_from_world[:, 3]
        rvec, _ = cv2.Rodrigues(rotation)
        pixels, _ = cv2.projectPoints(
            np.asarray(points, dtype=np.float64).reshape(-1, 1, 3), rvec, translation, self.intrinsics, self.distortion
        )
        return pixels.reshape(-1, 2)


def frame_cameras(transforms: Dict[str, Any]) -> Dict[str, FrameCamera]:
    """{image file name: camera} for every frame of a nerfstudio ``transforms.json`` dict."""
    cameras = {}
    for frame in transforms["frames"]:
        def value(key: str, default: float = 0.0) -> float:
            return float(frame.get(key, transforms.get(key, default)))

        intrinsics = np.array(
            [[value("fl_x"), 0.0, value("cx")], [0.0, value("fl_y"), value("cy")], [0.0, 0.0, 1.0]]
        )
        distortion = np.array([value("k1"), value("k2"), value("p1"), value("p2")])
        c2w = np.asarray(frame["transform_matrix"], dtype=np.float64).reshape(4, 4) @ OPENGL_TO_OPENCV
        name = frame["file_path"].replace("\\", "/").split("/")[-1]
        cameras[name] = FrameCamera(name, intrinsics, distortion, np.linalg.inv(c2w)[:3])
    return cameras


def triangulate_normalised(
    projections: Float[np.ndarray, "v 3 4"], normalised: Float[np.ndarray, "v 2"]
) -> Float[np.ndarray, "3"]:
    """The DLT point from v >= 2 views' [R | t] and undistorted normalised coordinates (module docstring)."""
    if len(projections) < 2:
        raise ValueError("a point needs at least two views")
    rows = np.concatenate(
        [normalised[:, :1] * projections[:, 2] - projections[:, 0], normalised[:, 1:] * projections[:, 2] - projections[:, 1]]
    )
    _, _, vt = np.linalg.svd(rows)
    return vt[-1, :3] / vt[-1, 3]


def normalised_residuals(
    projections: Float[np.ndarray, "v 3 4"], normalised: Float[np.ndarray, "v 2"], point: Float[np.ndarray, "3"]
) -> Float[np.ndarray, "v"]:
    """|x_observed - x_projected| in normalised coordinates (times the focal length: about pixels)."""
    in_camera = projections @ np.append(point, 1.0)
    return np.linalg.norm(in_camera[:, :2] / in_camera[:, 2:] - normalised, axis=1)


def triangulate(
    cameras: Sequence[FrameCamera], pixels: Float[np.ndarray, "v 2"]
) -> Float[np.ndarray, "3"]:
    """The point seen at ``pixels[k]`` (COLMAP convention) in ``cameras[k]``, k = 1..v, v >= 2 (DLT)."""
    normalised = np.array([camera.normalised(np.asarray(pixel)[None])[0] for camera, pixel in zip(cameras, pixels)])
    return triangulate_normalised(np.array([camera.cam_from_world for camera in cameras]), normalised.reshape(-1, 2))
