"""Plant masks from an orbit's own SfM points: geometry labels colour samples, colour labels pixels.

A capture that circles a plant has its subject on the orbit's axis. With camera centres c_i
(centroid c, orbit radius r = mean |c_i - c|) and the axis n through c normal to the best-fit
plane of the c_i, an SfM point X lies at radial distance

    rho(X) = |(X - c) - ((X - c) . n) n| / r.

Well-triangulated points (track length >= ``min_track_length``, reprojection error <=
``max_error_ratio`` x the median) with rho < ``inner_radius`` are the plant and its pot; those with
rho > ``outer_radius`` are background (greenhouse, hedge, floor far from the plant). Their 2-D
observations give, per capture, labelled colour samples (CIE Lab of the observed pixel). Every
pixel is then labelled by a k-nearest-neighbour vote in Lab among those samples,

    plant  <=>  #{plant samples among the k nearest} > k / 2,

then the pixels along the mask's edge are relabelled by the compositing model of a mixed pixel
(:func:`tomato_nerf.capture.masks.refine_edges`: plant when more than half covered), and holes
smaller than ``hole_fraction`` of the image are filled. Colours are classified once
per distinct 8-bit RGB value of an image, so the cost grows with the colours, not the pixels.
Too few samples of either class (no orbit, a flat subject) -> None; callers fall back to the
colour-index method (:func:`tomato_nerf.capture.masks.plant_mask`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Dict, Optional, Sequence, Tuple

import cv2
import numpy as np
from jaxtyping import Bool, Float, UInt8
from scipy import ndimage
from scipy.spatial import cKDTree
from skimage import color, morphology

from tomato_nerf.capture.masks import refine_edges


@dataclass
class SfmMaskOptions:
    """Settings of the SfM-labelled colour classifier; radii are fractions of the orbit radius."""

    inner_radius: float = 0.4
    """SfM points closer than this to the orbit's axis are plant/pot samples."""
    outer_radius: float = 1.0
    """SfM points farther than this from the orbit's axis (outside the camera circle) are background samples."""
    min_track_length: int = 3
    """Only points seen in at least this many images give samples (two-view points are often spurious)."""
    max_error_ratio: float = 3.0
    """Only points with reprojection error <= this x the median error give samples."""
    neighbours: int = 9
    """k of the k-nearest-neighbour vote (odd: no ties)."""
    min_samples: int = 50
    """Fewer plant or background samples than this: no classifier (fall back to colour indices)."""
    far_margin: float = 0.1
    """Pixels farther than this fraction of the long image side from every projected plant point are
    background too: they sample the textureless background (sky, white panels) where SfM has no points."""
    far_samples: int = 100
    """How many such pixels each image contributes (a fixed, seeded random subset)."""
    edge_window: int = 7
    """Box (px) of the plant / background colour means of the edge refinement
    (:func:`tomato_nerf.capture.masks.refine_edges`); 0: no refinement."""
    hole_fraction: float = 0.0005
    """Fill holes smaller than this fraction of the image (leaf texture, specular spots)."""


MAX_CIRCLE_RADIUS = 3.0
"""The fitted circle replaces the centroid only when its radius is below this many times the centres' mean
distance from their centroid (a 90-degree arc: ~2.2; a straight sweep: unbounded)."""


def orbit_frame(centres: Float[np.ndarray, "n 3"]) -> Tuple[np.ndarray, np.ndarray, float]:
    """(orbit centre c, unit axis n, orbit radius r) of camera centres on a roughly circular orbit or arc.

    n is the normal of the centres' best-fit plane; c is the centre of the circle fitted in that plane by
    linear least squares (Kasa: u^2 + v^2 + D u + E v + F = 0, c = (-D/2, -E/2)), so a partial orbit (180,
    270 degrees) has its axis through the plant, not through the centroid of the arc; r = mean |c_i - c|.
    Nearly collinear centres (no circle of bounded radius, :data:`MAX_CIRCLE_RADIUS`) keep the centroid."""
    centroid = centres.mean(axis=0)
    offsets = centres - centroid
    basis = np.linalg.svd(offsets, full_matrices=False)[2]
    axis = basis[-1]
    spread = float(np.linalg.norm(offsets, axis=1).mean())
    centre = centroid
    if len(centres) >= 3 and spread > 0:
        u, v = offsets @ basis[0], offsets @ basis[1]
        (d, e, f), *_ = np.linalg.lstsq(np.stack([u, v, np.ones_like(u)], axis=1), -(u * u + v * v), rcond=None)
        squared = 0.25 * (d * d + e * e) - f
        if squared > 0 and np.sqrt(squared) < MAX_CIRCLE_RADIUS * spread:
            centre = centroid - 0.5 * d * basis[0] - 0.5 * e * basis[1]
    radius = float(np.linalg.norm(centres - centre, axis=1).mean())
    return centre, axis, max(radius, 1e-12)


def radial_distance(points: Float[np.ndarray, "m 3"], centroid: np.ndarray, axis: np.ndarray, radius: float) -> np.ndarray:
    """rho: distance of each point from the axis through ``centroid`` along ``axis``, in orbit radii."""
    offsets = points - centroid
    return np.linalg.norm(offsets - np.outer(offsets @ axis, axis), axis=1) / radius


def rgb_to_lab(rgb: UInt8[np.ndarray, "m 3"]) -> Float[np.ndarray, "m 3"]:
    return color.rgb2lab(rgb.reshape(-1, 1, 3).astype(np.float32) / 255.0).reshape(-1, 3)


def _as_uint8(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)[..., :3]
    if image.dtype == np.uint8:
        return image
    return np.clip(np.round(image * 255.0 if image.max() <= 1.0 else image), 0, 255).astype(np.uint8)


def sfm_samples(
    reconstruction, names: Sequence[str], load: Callable[[str], np.ndarray], options: SfmMaskOptions
) -> Tuple[Optional[np.ndarray], Optional[np.ndarray]]:
    """(Lab colours (m, 3), labels (m,) with 1 = plant) of the observations of labelled SfM points.

    ``names`` are the images to sample, ``load(name)`` reads one (RGB, uint8 or [0, 1] floats)."""
    centres = np.array([im.projection_center() for im in reconstruction.images.values() if im.has_pose])
    point_ids = np.array(list(reconstruction.points3D.keys()))
    if len(centres) < 3 or len(point_ids) == 0:
        return None, None
    points = reconstruction.points3D
    xyz = np.array([points[i].xyz for i in point_ids])
    errors = np.array([points[i].error for i in point_ids])
    tracks = np.array([points[i].track.length() for i in point_ids])
    rho = radial_distance(xyz, *orbit_frame(centres))
    reliable = (tracks >= options.min_track_length) & (errors <= options.max_error_ratio * np.median(errors))
    label = np.where(rho < options.inner_radius, 1, np.where(rho > options.outer_radius, 0, -1))
    label_of = dict(zip(point_ids.tolist(), np.where(reliable, label, -1).tolist()))
    plant_points = xyz[reliable & (label == 1)]
    colours, labels = [], []
    wanted = set(names)
    rng = np.random.default_rng(0)
    for image in reconstruction.images.values():
        if not image.has_pose or image.name not in wanted:
            continue
        pixels = _as_uint8(load(image.name))
        height, width = pixels.shape[:2]
        far = far_from_points(image, plant_points, (height, width), options.far_margin * max(height, width))
        rows, cols = np.nonzero(far)
        pick = rng.choice(len(rows), size=min(options.far_samples, len(rows)), replace=False)
        colours.extend(pixels[rows[pick], cols[pick]])
        labels.extend([0] * len(pick))
        for point2d in image.points2D:
            if not point2d.has_point3D() or label_of.get(point2d.point3D_id, -1) < 0:
                continue
            u, v = int(point2d.xy[0]), int(point2d.xy[1])  # pixel (v, u) spans [u, u+1) x [v, v+1)
            if 0 <= u < width and 0 <= v < height:
                colours.append(pixels[v, u])
                labels.append(label_of[point2d.point3D_id])
    if not colours:
        return None, None
    return rgb_to_lab(np.array(colours, dtype=np.uint8)), np.array(labels, dtype=np.int8)


def project_to_pixels(image, points: Float[np.ndarray, "m 3"], shape: Tuple[int, int], scale: float = 1.0) -> tuple:
    """(rows, cols, visible) of world ``points`` in the pycolmap ``image``, on a pixel grid ``scale`` times coarser
    than the frame (pixel (i, j) spans [j, j+1) x [i, i+1) of that grid); visible: in front of the camera and
    inside ``shape``. Rows and columns of points that are not visible are 0."""
    cam_from_world = image.cam_from_world().matrix()
    in_camera = points @ cam_from_world[:, :3].T + cam_from_world[:, 3]
    front = in_camera[:, 2] > 0
    uv = np.full((len(points), 2), -1.0)
    if front.any():
        uv[front] = image.camera.img_from_cam(in_camera[front])
    uv = np.where(np.isfinite(uv), np.clip(uv, -1.0, 1e9), -1.0)  # points grazing the camera plane project far off
    cols, rows = np.floor(uv[:, 0] / scale).astype(np.int64), np.floor(uv[:, 1] / scale).astype(np.int64)
    visible = front & (cols >= 0) & (cols < shape[1]) & (rows >= 0) & (rows < shape[0])
    return np.where(visible, rows, 0), np.where(visible, cols, 0), visible


def camera_depth(image, points: Float[np.ndarray, "m 3"]) -> Float[np.ndarray, "m"]:
    """z of world ``points`` in the camera of the pycolmap ``image``."""
    cam_from_world = image.cam_from_world().matrix()
    return points @ cam_from_world[2, :3] + cam_from_world[2, 3]


def nearest_depth(pixels: tuple, depth: Float[np.ndarray, "m"], shape: tuple, width: int) -> Float[np.ndarray, "h w"]:
    """Nearest ``depth`` per pixel of a grid of ``shape`` from points at ``pixels`` ((rows, cols, visible) of
    :func:`project_to_pixels`), each drawn ``width`` px wide (inf: none)."""
    rows, cols, visible = pixels
    nearest = np.full(shape, np.inf, dtype=np.float32)
    np.minimum.at(nearest, (rows[visible], cols[visible]), depth[visible].astype(np.float32))
    return cv2.erode(nearest, np.ones((width, width), np.uint8))


def mask_votes(
    reconstruction, masks: Dict[str, Bool[np.ndarray, "h w"]], world: Float[np.ndarray, "m 3"], scale: float = 1.0
) -> Tuple[np.ndarray, np.ndarray, Dict[str, tuple]]:
    """(inside, seen, pixels): per point of ``world``, how many posed views with a mask have it inside their mask
    and how many see it at all; ``pixels[name]`` = that view's (rows, cols, visible) (:func:`project_to_pixels`)."""
    inside = np.zeros(len(world), dtype=np.int32)
    seen = np.zeros(len(world), dtype=np.int32)
    pixels: Dict[str, tuple] = {}
    for image in reconstruction.images.values():
        if not image.has_pose or image.name not in masks:
            continue
        mask = masks[image.name]
        rows, cols, visible = project_to_pixels(image, world, mask.shape, scale)
        pixels[image.name] = (rows, cols, visible)
        inside[visible] += mask[rows[visible], cols[visible]]
        seen += visible
    return inside, seen, pixels


def far_from_points(image, points: Float[np.ndarray, "m 3"], shape: Tuple[int, int], margin: float) -> Bool[np.ndarray, "h w"]:
    """Pixels farther than ``margin`` px from the projection of every point in front of the camera."""
    if len(points) == 0:
        return np.zeros(shape, dtype=bool)
    rows, cols, visible = project_to_pixels(image, points, shape)
    hits = np.zeros(shape, dtype=bool)
    hits[rows[visible], cols[visible]] = True
    if not hits.any():
        return np.ones(shape, dtype=bool)
    return ndimage.distance_transform_edt(~hits) > margin


class ColourVote:
    """k-nearest-neighbour plant/background vote in Lab among labelled colour samples."""

    def __init__(self, lab: Float[np.ndarray, "m 3"], labels: np.ndarray, options: SfmMaskOptions) -> None:
        self.tree = cKDTree(lab)
        self.labels = labels.astype(np.float32)
        self.options = options

    @classmethod
    def fit(cls, lab: Optional[np.ndarray], labels: Optional[np.ndarray], options: SfmMaskOptions) -> Optional["ColourVote"]:
        """None unless both classes have ``options.min_samples`` samples."""
        if lab is None or labels is None:
            return None
        if min(int((labels == 1).sum()), int((labels == 0).sum())) < options.min_samples:
            return None
        return cls(lab, labels, options)

    def plant_fraction(self, image: np.ndarray) -> Float[np.ndarray, "h w"]:
        """Fraction of plant samples among the k nearest (in Lab) of every pixel's colour."""
        pixels = _as_uint8(image)
        packed = (pixels[..., 0].astype(np.int32) << 16) | (pixels[..., 1].astype(np.int32) << 8) | pixels[..., 2]
        unique, inverse = np.unique(packed.ravel(), return_inverse=True)
        rgb = np.stack([(unique >> 16) & 255, (unique >> 8) & 255, unique & 255], axis=1).astype(np.uint8)
        k = min(self.options.neighbours, len(self.labels))
        _, index = self.tree.query(rgb_to_lab(rgb), k=k)
        votes = self.labels[index.reshape(len(unique), k)].mean(axis=1)
        return votes[inverse].reshape(pixels.shape[:2])

    def mask(self, image: np.ndarray) -> Bool[np.ndarray, "h w"]:
        mask = self.plant_fraction(image) > 0.5
        if self.options.edge_window > 0:
            mask = refine_edges(image, mask, self.options.edge_window)
        return morphology.remove_small_holes(mask, max_size=int(self.options.hole_fraction * mask.size) + 1)


def sfm_colour_classifier(
    reconstruction, names: Sequence[str], load: Callable[[str], np.ndarray], options: Optional[SfmMaskOptions] = None
) -> Optional[ColourVote]:
    """The capture's classifier from its SfM points, or None when the samples are too few (see module doc)."""
    options = options or SfmMaskOptions()
    lab, labels = sfm_samples(reconstruction, names, load, options)
    return ColourVote.fit(lab, labels, options)
