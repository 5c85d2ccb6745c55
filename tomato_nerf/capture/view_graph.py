"""Look-alike views: verified image pairs that a reconstruction contradicts.

Feature matching verifies each image pair on its own (a fundamental matrix or homography with enough inliers).
In a scene with repetitive or symmetric structure -- a square-tiled floor, identical glass panes, a row of
look-alike plants -- two views taken 90 deg apart around the plant can look alike and pass that test with
matches that are all wrong (doppelgangers: Cai et al. 2023, "Doppelgangers: Learning to Disambiguate Images of
Similar Structures"). Measured on 40-view 256 px greenhouse orbits with a regular floor and walls (exhaustive
matching, true poses known): 123 of 230 verified pairs had more than 20 % of their inliers over 3 px off the true
epipolar lines (19 % of all inliers, most of them in pairs 90 deg apart: the tiled room is square); with a random
texture 68 of 318 pairs, 7.9 % of the inliers, spread thinly (its model contradicts none of its pairs).

A model that is roughly right exposes them: for each verified pair whose two images have poses, the
essential matrix of the model's relative pose ``E = [t]_x R`` (``x2 = R x1 + t``) gives each inlier match,
in normalised camera coordinates ``x1, x2`` (distortion removed by the model's camera), the symmetric
epipolar distance

    d = f / 2 * |x2^T E x1| * (1 / |(E x1)_{1:2}| + 1 / |(E^T x2)_{1:2}|)     (pixels; f the mean focal)

and the pair is *contradicted* when more than :data:`CONTRADICTED_SHARE` of its inliers have
``d > MAX_EPIPOLAR_PX``. A capture has look-alike views when the model contradicts
:data:`MIN_LOOKALIKE_PAIRS` of its pairs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Tuple

import numpy as np
from jaxtyping import Float

MAX_EPIPOLAR_PX = 4.0
"""A match farther than this from its epipolar line under the model is wrong for the model (the mapper's own
point filter is 4 px)."""
CONTRADICTED_SHARE = 0.5
"""A pair is contradicted when more than this share of its inliers is wrong for the model (a true pair with a
few wrong matches is not)."""
MIN_LOOKALIKE_PAIRS = 1
"""The capture has look-alike views when the model contradicts at least this many verified pairs. Measured share
of the verified inliers in contradicted pairs, 40-view 256 px orbits: regular greenhouse texture 0.09-0.19
(exhaustive matching) and 0.003-0.025 (sequential, the retry); random texture 0 pairs of 139-395 (exhaustive
images and sequential video, seeds 101, 102); background at infinity 0.004-0.07 (few features, seeds 101, 102).
A share threshold of 0.03 kept a sequential model of the regular seed 102 at 0.025 with 40 % of its views within
1 deg / 1 %, one of 0.005 an infinity-background model at 0.004 with 60 %."""


def skew(vector: Float[np.ndarray, "3"]) -> Float[np.ndarray, "3 3"]:
    """[v]_x with [v]_x w = v x w."""
    x, y, z = vector
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def epipolar_distances(
    first: Float[np.ndarray, "n 2"],
    second: Float[np.ndarray, "n 2"],
    rotation: Float[np.ndarray, "3 3"],
    translation: Float[np.ndarray, "3"],
    focal: float,
) -> Float[np.ndarray, " n"]:
    """Symmetric epipolar distance (pixels, module docstring) of matches given in normalised camera coordinates
    of two views with ``x2 = rotation x1 + translation``."""
    essential = skew(np.asarray(translation, float)) @ np.asarray(rotation, float)
    x1 = np.c_[np.asarray(first, float), np.ones(len(first))]
    x2 = np.c_[np.asarray(second, float), np.ones(len(second))]
    line_in_second = x1 @ essential.T
    line_in_first = x2 @ essential
    residual = np.abs(np.sum(x2 * line_in_second, axis=1))
    tiny = 1e-12
    return 0.5 * focal * residual * (
        1.0 / np.maximum(np.hypot(line_in_second[:, 0], line_in_second[:, 1]), tiny)
        + 1.0 / np.maximum(np.hypot(line_in_first[:, 0], line_in_first[:, 1]), tiny)
    )


@dataclass
class ViewGraphReport:
    """The verified pairs a model contradicts."""

    contradicted: List[Tuple[int, int]] = field(default_factory=list)
    """(image id, image id) of the contradicted pairs (database ids)."""
    pairs_checked: int = 0
    inlier_share: float = 0.0
    """Share of the checked pairs' inliers that lie in contradicted pairs."""

    @property
    def lookalike(self) -> bool:
        return len(self.contradicted) >= MIN_LOOKALIKE_PAIRS

    def summary(self) -> str:
        return (f"{len(self.contradicted)} of {self.pairs_checked} matched pairs ({self.inlier_share:.1%} of the matches) "
                f"contradict the model")


def contradicted_pairs(database: Path, reconstruction) -> ViewGraphReport:
    """Check every verified pair of ``database`` whose two images have a pose in ``reconstruction``."""
    import pycolmap

    posed = {image.name: image for image in reconstruction.images.values() if image.has_pose}
    db = pycolmap.Database.open(database)
    try:
        names = {image.image_id: image.name for image in db.read_all_images()}
        pair_ids, geometries = db.read_two_view_geometries()
        keypoints = {}
        report = ViewGraphReport()
        inliers_total = inliers_contradicted = 0
        for pair_id, geometry in zip(pair_ids, geometries):
            matches = geometry.inlier_matches
            first_id, second_id = pycolmap.pair_id_to_image_pair(pair_id)
            first, second = posed.get(names.get(first_id)), posed.get(names.get(second_id))
            if len(matches) == 0 or first is None or second is None:
                continue
            for image_id in (first_id, second_id):
                if image_id not in keypoints:
                    keypoints[image_id] = db.read_keypoints(image_id)[:, :2].astype(np.float64)
            camera1, camera2 = reconstruction.cameras[first.camera_id], reconstruction.cameras[second.camera_id]
            relative = second.cam_from_world() * first.cam_from_world().inverse()
            distances = epipolar_distances(
                camera1.cam_from_img(keypoints[first_id][matches[:, 0]]),
                camera2.cam_from_img(keypoints[second_id][matches[:, 1]]),
                relative.rotation.matrix(), relative.translation,
                0.5 * (camera1.mean_focal_length() + camera2.mean_focal_length()),
            )
            report.pairs_checked += 1
            inliers_total += len(matches)
            if np.mean(distances > MAX_EPIPOLAR_PX) > CONTRADICTED_SHARE:
                report.contradicted.append((int(first_id), int(second_id)))
                inliers_contradicted += len(matches)
    finally:
        db.close()
    report.inlier_share = inliers_contradicted / max(inliers_total, 1)
    return report


def drop_pairs(database: Path, pairs: List[Tuple[int, int]]) -> None:
    """Remove the verified geometry of ``pairs`` so that the mapper no longer uses them."""
    import pycolmap

    db = pycolmap.Database.open(database)
    try:
        for first_id, second_id in pairs:
            db.delete_two_view_geometry(first_id, second_id)
    finally:
        db.close()
