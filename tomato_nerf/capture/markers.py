"""Square fiducial markers (ArUco, AprilTag) in the frames, with OpenCV's ``cv2.aruco``.

Corners are refined to sub-pixel accuracy (``CORNER_REFINE_SUBPIX``) and returned in COLMAP's pixel
convention (see :mod:`tomato_nerf.capture.triangulation`), in OpenCV's order: the marker's top-left,
top-right, bottom-right, bottom-left corner of its outer black square.
"""

from __future__ import annotations

from typing import Dict, Literal, Optional

import cv2
import numpy as np
from jaxtyping import Float
from scipy import ndimage

from tomato_nerf.capture.triangulation import OPENCV_TO_COLMAP_PX, FrameCamera

MarkerDictionary = Literal[
    "DICT_4X4_50",
    "DICT_4X4_100",
    "DICT_5X5_50",
    "DICT_5X5_100",
    "DICT_6X6_50",
    "DICT_6X6_250",
    "DICT_7X7_50",
    "DICT_ARUCO_ORIGINAL",
    "DICT_APRILTAG_16h5",
    "DICT_APRILTAG_25h9",
    "DICT_APRILTAG_36h10",
    "DICT_APRILTAG_36h11",
]
"""The cv2.aruco dictionaries offered (ArUco families and the AprilTag families OpenCV reads)."""


def marker_detector(dictionary: MarkerDictionary) -> cv2.aruco.ArucoDetector:
    """An ArucoDetector for ``dictionary`` with sub-pixel corner refinement."""
    parameters = cv2.aruco.DetectorParameters()
    parameters.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    parameters.cornerRefinementWinSize = 4
    parameters.cornerRefinementMaxIterations = 50
    parameters.cornerRefinementMinAccuracy = 0.01
    return cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), parameters)


def detect_markers(
    detector: cv2.aruco.ArucoDetector, image: np.ndarray, camera: Optional[FrameCamera] = None
) -> Dict[int, Float[np.ndarray, "4 2"]]:
    """{marker id: its 4 corners} in an RGB image (uint8 or float in [0, 1]); ids seen twice are dropped
    (two copies of one marker cannot be told apart across frames). With the frame's ``camera`` the corners
    are refined from the sides' edges (:func:`refine_edges`), else they are cornerSubPix's."""
    if image.dtype != np.uint8:
        image = np.clip(np.round(np.asarray(image) * 255.0), 0, 255).astype(np.uint8)
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image
    intensity = linear_luminance(image)
    # in sRGB values and in linear light (stretched to 0-255: a small or dim marker's cells stand out more there)
    detections = {}
    for view in (grey, np.clip(np.round(intensity / max(float(intensity.max()), 1e-6) * 255.0), 0, 255).astype(np.uint8)):
        corners, ids, _ = detector.detectMarkers(view)
        if ids is not None and len(ids) > len(detections.get("ids", ())):
            detections = {"ids": ids.ravel().tolist(), "corners": corners}
    if not detections:
        return {}
    cells = detector.getDictionary().markerSize + 2 * detector.getDetectorParameters().markerBorderBits
    found: Dict[int, np.ndarray] = {}
    repeated = set()
    for marker_id, marker_corners in zip(detections["ids"], detections["corners"]):
        if marker_id in found:
            repeated.add(marker_id)
        points = marker_corners.reshape(4, 2).astype(np.float64) + OPENCV_TO_COLMAP_PX
        if camera is not None:
            refined = refine_edges(intensity, points, camera, cells)
            points = refined if refined is not None else points
        found[marker_id] = points
    return {key: value for key, value in found.items() if key not in repeated}

def linear_luminance(image: np.ndarray) -> Float[np.ndarray, "h w"]:
    """Relative luminance Y = 0.2126 R + 0.7152 G + 0.0722 B of an sRGB uint8 image, in linear light (IEC 61966-2-1
    decoding: c / 12.92 below 0.04045, ((c + 0.055) / 1.055)^2.4 above). Lens blur and pixel area mix light
    linearly, so an edge's mid-level crossing is unbiased there; in sRGB values it lies towards the dark side (a
    marker's sides are found short)."""
    values = np.asarray(image, dtype=np.float64) / 255.0
    linear = np.where(values <= 0.04045, values / 12.92, ((values + 0.055) / 1.055) ** 2.4)
    return linear @ np.array([0.2126, 0.7152, 0.0722]) if linear.ndim == 3 else linear


EDGE_PASSES = 4
EDGE_SETTLED_PX = 0.01


def refine_edges(
    grey: Float[np.ndarray, "h w"], corners: Float[np.ndarray, "4 2"], camera: FrameCamera, cells: int
) -> Optional[Float[np.ndarray, "4 2"]]:
    """Corners from the sides' edges (:func:`edge_corners`), re-read around the corners found until they move less
    than ``EDGE_SETTLED_PX`` (at most ``EDGE_PASSES`` readings). One reading keeps part of its starting corners'
    error: a profile window off the edge by d reads its dark level deeper in the border and its bright level inside
    the blur, so the mid level, and the crossing, move towards d; each re-reading starts closer to the edge. None
    when a reading fails before any succeeded."""
    refined = None
    for _ in range(EDGE_PASSES):
        reading = edge_corners(grey, corners if refined is None else refined, camera, cells)
        if reading is None:
            break
        moved = np.inf if refined is None else float(np.abs(reading - refined).max())
        refined = reading
        if moved < EDGE_SETTLED_PX:
            break
    return refined


def edge_corners(
    grey: Float[np.ndarray, "h w"], corners: Float[np.ndarray, "4 2"], camera: FrameCamera, cells: int
) -> Optional[Float[np.ndarray, "4 2"]]:
    """Corners as the intersections of the 4 sides' lines, each fitted through sub-pixel edge points.

    cornerSubPix is biased inwards on a blurred, perspective-distorted corner; the mid-level crossing of a
    straight edge is not, for any symmetric blur.
    Along each side (the middle 70 %, away from the corners) the intensity profile across it is read with
    bilinear interpolation within 0.45 cell (measured across that side) of the edge, in linear light (inside
    lies the marker's black border, one cell wide; outside its white margin), the crossing of (dark + bright) / 2 located, the points undistorted to
    normalised coordinates (where the side is straight), a line fitted (total least squares) and the lines
    intersected; the corners go back to pixels through the camera's distortion. None if a side has < 4 points.
    """
    side = float(np.mean(np.linalg.norm(corners - np.roll(corners, -1, axis=0), axis=1)))
    centre = corners.mean(axis=0)
    lines = []
    for k in range(4):
        start, end = corners[k], corners[(k + 1) % 4]
        direction = (end - start) / np.linalg.norm(end - start)
        normal = np.array([-direction[1], direction[0]])
        if normal @ (start - centre) < 0:
            normal = -normal  # outwards
        # a cell across this side (foreshortened sides have thin cells): the profile stays within the black
        # border inside and the white margin outside
        across = float(np.mean(np.abs((corners[[(k + 2) % 4, (k + 3) % 4]] - start) @ normal)))
        reach = float(np.clip(0.45 * across / cells, 0.75, 6.0))
        offsets = np.linspace(-reach, reach, int(np.ceil(8 * reach)) + 1)
        along = np.linspace(0.15, 0.85, max(8, int(side * 0.7)))
        base = start + along[:, None] * (end - start)
        samples = base[:, None, :] + offsets[None, :, None] * normal  # (points, offsets, 2), COLMAP pixels
        rows, columns = samples[..., 1] - OPENCV_TO_COLMAP_PX, samples[..., 0] - OPENCV_TO_COLMAP_PX
        profile = ndimage.map_coordinates(grey, [rows.ravel(), columns.ravel()], order=1, mode="nearest")
        profile = profile.reshape(samples.shape[:2])
        quarter = max(1, len(offsets) // 4)
        dark, bright = profile[:, :quarter].mean(axis=1), profile[:, -quarter:].mean(axis=1)
        points = []
        least = 0.5 * np.median(bright - dark)  # a leaf or a shadow over the edge: no clear dark -> bright step
        for row, low, high, point in zip(profile, dark, bright, base):
            if not high - low > least:
                continue
            above = np.nonzero(row >= (low + high) / 2)[0]
            if len(above) == 0 or above[0] == 0:
                continue
            i = above[0]
            frac = ((low + high) / 2 - row[i - 1]) / (row[i] - row[i - 1])
            points.append(point + (offsets[i - 1] + frac * (offsets[i] - offsets[i - 1])) * normal)
        if len(points) < 4:
            return None
        lines.append(_fit_line(camera.normalised(np.asarray(points))))
    refined = []
    for k in range(4):
        meet = np.cross(lines[(k - 1) % 4], lines[k])  # corner k joins side k-1 and side k
        if abs(meet[2]) < 1e-12:
            return None
        refined.append(meet[:2] / meet[2])
    rays = np.concatenate([np.asarray(refined), np.ones((4, 1))], axis=1)
    pixels, _ = cv2.projectPoints(rays.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.intrinsics, camera.distortion)
    return pixels.reshape(4, 2)


def _fit_line(points: Float[np.ndarray, "n 2"]) -> Float[np.ndarray, "3"]:
    """Homogeneous line through 2-D points (total least squares), refitted once without the points farther
    than 3 robust sigmas (a leaf or a glare over part of a side)."""
    keep = np.ones(len(points), dtype=bool)
    for _ in range(2):
        mean = points[keep].mean(axis=0)
        _, _, vt = np.linalg.svd(points[keep] - mean)
        normal = vt[1]
        distance = np.abs((points - mean) @ normal)
        sigma = 1.4826 * np.median(distance[keep]) + 1e-12
        if (distance <= 3 * sigma).sum() < 4:
            break
        keep = distance <= 3 * sigma
    return np.append(normal, -normal @ mean)
