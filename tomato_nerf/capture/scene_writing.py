"""The chosen SfM model as nerfstudio reads it: transforms.json content, colmap/sparse/0, sparse_pc.ply, sparse depth.

:func:`transforms_from_model` builds in memory what ``nerfstudio.process_data.colmap_utils.colmap_to_json`` writes
(OPENCV intrinsics and distortion, OpenGL camera axes, ``applied_transform``), so process-data writes
transforms.json once, after adding its own keys.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Dict

import numpy as np
from jaxtyping import Float

PLY_NAME = "sparse_pc.ply"


def applied_transform() -> Float[np.ndarray, "3 4"]:
    """nerfstudio's world change from COLMAP's (y down) to z up: swap y and z, flip the new z."""
    transform = np.eye(4)[:3, :]
    transform = transform[np.array([0, 2, 1]), :]
    transform[2, :] *= -1
    return transform


def _camera_params(camera: Any) -> Dict[str, Any]:
    """transforms.json's intrinsics and distortion keys of a pycolmap camera (nerfstudio's parser)."""
    from nerfstudio.data.utils.colmap_parsing_utils import Camera
    from nerfstudio.process_data.colmap_utils import parse_colmap_camera_params

    return parse_colmap_camera_params(Camera(camera.camera_id, camera.model.name, camera.width, camera.height,
                                             np.asarray(camera.params, dtype=np.float64)))


def transforms_from_model(reconstruction: Any) -> Dict[str, Any]:
    """nerfstudio's transforms.json dict of a pycolmap model, as ``colmap_to_json`` makes it from the written model
    (without ``colmap_im_id``), the frames of the registered images sorted by file path."""
    from nerfstudio.process_data.colmap_utils import qvec2rotmat

    cameras = dict(reconstruction.cameras)
    single = set(cameras) == {1}
    out: Dict[str, Any] = _camera_params(cameras[1]) if single else {}
    frames = []
    for image in reconstruction.images.values():
        if not image.has_pose:
            continue
        pose = image.cam_from_world()
        x, y, z, w = np.asarray(pose.rotation.quat, dtype=np.float64)
        w2c = np.concatenate([qvec2rotmat(np.array([w, x, y, z])), np.asarray(pose.translation, dtype=np.float64).reshape(3, 1)], 1)
        w2c = np.concatenate([w2c, np.array([[0, 0, 0, 1]])], 0)
        c2w = np.linalg.inv(w2c)
        c2w[0:3, 1:3] *= -1  # COLMAP's camera axes (OpenCV) to nerfstudio's (OpenGL)
        c2w = c2w[np.array([0, 2, 1, 3]), :]
        c2w[2, :] *= -1
        frame: Dict[str, Any] = {"file_path": Path(f"./images/{image.name}").as_posix(), "transform_matrix": c2w.tolist()}
        if not single:
            frame.update(_camera_params(cameras[image.camera_id]))
        frames.append(frame)
    out["frames"] = sorted(frames, key=lambda frame: frame["file_path"])
    out["applied_transform"] = applied_transform().tolist()
    out["ply_file_path"] = PLY_NAME
    return out


def sparse_points(reconstruction: Any) -> Float[np.ndarray, "n 3"]:
    """The model's 3-D points in transforms.json's world (:func:`applied_transform`), as sparse_pc.ply holds them."""
    xyz = np.array([point.xyz for point in reconstruction.points3D.values()], dtype=np.float64).reshape(-1, 3)
    transform = applied_transform()
    return xyz @ transform[:, :3].T + transform[:, 3]


def write_model(reconstruction: Any, scene_dir: Path) -> None:
    """``colmap/sparse/0`` (the chosen model) and, from it, nerfstudio's ``sparse_pc.ply`` (ASCII, colours)."""
    import torch
    from nerfstudio.process_data.colmap_utils import create_ply_from_colmap

    model_dir = scene_dir / "colmap" / "sparse" / "0"
    model_dir.mkdir(parents=True, exist_ok=True)
    reconstruction.write(model_dir)
    create_ply_from_colmap(PLY_NAME, model_dir, scene_dir, torch.from_numpy(applied_transform()).float())


def write_sparse_depth(reconstruction, scene_dir: Path, folder: str = "sparse_depth") -> Dict[str, str]:
    """One ``<folder>/<image stem>.npy`` per registered image; returns {image name: relative path}.

    Format: a float32 array of shape (K, 4), one row per SfM point seen in the image:
    ``u, v, depth, error``. ``u, v`` are pixel coordinates in ``images/`` (full resolution) with
    (0, 0) the top-left corner of the top-left pixel, i.e. pixel (row i, column j) spans
    [j, j+1) x [i, i+1) (COLMAP's and nerfstudio's convention: its ray through pixel (i, j) uses
    (j + 0.5, i + 0.5)); divide u, v by N for ``images_N``. ``depth`` is the z-depth of the point
    along the camera's optical axis (not the ray length), in the units of ``transforms.json``
    before nerfstudio's ``dataparser_scale`` (multiply by it). ``error`` is the point's mean
    reprojection error in pixels (a confidence: DS-NeRF weights by it). transforms.json names the
    file of each frame under ``sparse_depth_path``. Keypoints that SIFT's sub-pixel refinement put past the
    image's edge (v = 288.2 in a 288 px frame) are left out: they are no pixel of the image.
    """
    (scene_dir / folder).mkdir(parents=True, exist_ok=True)
    points = reconstruction.points3D
    paths: Dict[str, str] = {}
    for image in reconstruction.images.values():
        if not image.has_pose:
            continue
        cam_from_world = image.cam_from_world()
        width, height = image.camera.width, image.camera.height
        rows = []
        for point2d in image.points2D:
            u, v = point2d.xy
            if not point2d.has_point3D() or not (0.0 <= u <= width and 0.0 <= v <= height):
                continue
            point = points[point2d.point3D_id]
            depth = float((cam_from_world * point.xyz)[2])
            if depth <= 0:
                continue
            rows.append((point2d.xy[0], point2d.xy[1], depth, point.error))
        relative = f"{folder}/{Path(image.name).stem}.npy"
        np.save(scene_dir / relative, np.asarray(rows, dtype=np.float32).reshape(-1, 4))
        paths[image.name] = relative
    return paths
