"""process-data's scene files (`scene_writing`): what it writes, ns-train's checks accept."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from tomato_nerf.capture.scene_writing import write_sparse_depth
from tomato_nerf.data.sparse_depth import read_sparse_depth_file


class _Identity:
    """cam_from_world of a camera at the origin looking along +z."""

    def __mul__(self, xyz):
        return np.asarray(xyz, dtype=float)


def _keypoint(u: float, v: float, point_id: int) -> SimpleNamespace:
    return SimpleNamespace(xy=np.array([u, v]), point3D_id=point_id, has_point3D=lambda: True)


def test_sparse_depth_leaves_out_keypoints_refined_past_the_image_edge(tmp_path):
    """SIFT's sub-pixel refinement can put a keypoint at v = 288.2 in a 288 px frame; ns-train refuses such a row."""
    points = {k: SimpleNamespace(xyz=np.array([0.0, 0.0, 2.0 + k]), error=0.5) for k in range(3)}
    keypoints = [_keypoint(10.0, 20.0, 0), _keypoint(287.99, 288.0, 1), _keypoint(150.0, 288.22, 2)]
    image = SimpleNamespace(name="frame_00005.png", has_pose=True, cam_from_world=_Identity,
                            camera=SimpleNamespace(width=288, height=288), points2D=keypoints)
    model = SimpleNamespace(points3D=points, images={1: image})
    paths = write_sparse_depth(model, tmp_path)
    rows = read_sparse_depth_file(tmp_path / paths["frame_00005.png"], width=288, height=288)  # raises on a row outside
    np.testing.assert_allclose(rows[:, :3], [[10.0, 20.0, 2.0], [287.99, 288.0, 3.0]], rtol=1e-6)
