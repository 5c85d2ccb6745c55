"""Traits from a cloud made as a trained field's export is made: every view's pixels back-projected at their
depth, with the rendered (lit, shaded) colour, 2 mm depth noise and view-dependent density and holes, instead of
the true surface's albedo at uniform density."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from tomato_nerf.point_cloud_io import write_ply
from tomato_nerf.traits.command import Traits
from tomato_nerf.traits.scoring import score_traits


def _views_cloud(scene: Path, noise: float = 0.002) -> Path:
    meta = json.loads((scene / "transforms.json").read_text())
    rng = np.random.default_rng(0)
    points, colours = [], []
    for frame in meta["frames"]:
        rgb = np.asarray(Image.open(scene / frame["file_path"]))
        depth = cv2.imread(str(scene / frame["depth_file_path"]), cv2.IMREAD_UNCHANGED).astype(np.float64) / 1000.0
        rows, cols = np.nonzero(depth)
        z = depth[rows, cols] + rng.normal(scale=noise, size=len(rows))
        camera = np.stack([(cols + 0.5 - meta["cx"]) / meta["fl_x"] * z, -(rows + 0.5 - meta["cy"]) / meta["fl_y"] * z, -z], 1)
        c2w = np.asarray(frame["transform_matrix"])
        points.append(camera @ c2w[:3, :3].T + c2w[:3, 3])  # OpenGL camera: x right, y up, looking along -z
        colours.append(rgb[rows, cols])
    write_ply(scene / "views_cloud.ply", np.concatenate(points), np.concatenate(colours))
    return scene / "views_cloud.ply"


@pytest.fixture(scope="module")
def rendered_scene(tmp_path_factory) -> Path:
    from tomato_nerf.synth import make_scene

    folder = tmp_path_factory.mktemp("traits_views") / "scene"
    return make_scene(folder, kind="tomato", views=16, res=96, seed=11, gt_points=20_000).path


def test_traits_from_rendered_views_match_the_truth(rendered_scene, tmp_path):
    data = Traits(source=_views_cloud(rendered_scene), output_dir=tmp_path / "traits").main()
    score = score_traits(data, json.loads((rendered_scene / "traits_truth.json").read_text()))
    assert score["precision"] == 1.0 and score["recall"] >= 0.75  # 7 of 8 when written
    assert score["median_equatorial_diameter_error"] <= 0.03 and score["median_polar_diameter_error"] <= 0.04
    assert score["height_error"] <= 0.01
    assert score["stage_agreement"] >= 0.8  # lit colours: the hue, not the brightness, gives the stage
