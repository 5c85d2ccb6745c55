"""What `tomato-nerf traits` accepts: a run folder finds its exported cloud and its scene; the dataparser frame."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from tomato_nerf.traits.frame import rotation_to_z
from tomato_nerf.traits.sources import dataparser_to_scene, resolve_input

# the head of a nerfstudio config.yml, as ns-train writes it (Python objects as YAML tags; a class that has
# moved since must not stop us reading the scene's path)
CONFIG = """!!python/object:tomato_nerf.trainer.TomatoTrainerConfig
method_name: tomato-nerf-fast
pipeline: !!python/object:tomato_nerf.pipelines.moved_away.TomatoPipelineConfig
  _target: !!python/name:tomato_nerf.pipelines.moved_away.TomatoPipeline ''
  datamanager: !!python/object:tomato_nerf.data.multiscale_datamanager.TomatoDataManagerConfig
    data: !!python/object/apply:pathlib.PosixPath
{parts}
    dataparser: !!python/object:nerfstudio.data.dataparsers.nerfstudio_dataparser.NerfstudioDataParserConfig
      data: !!python/object/apply:pathlib.PosixPath []
"""


def _plant_folder(scene: Path, plant: Path) -> Path:
    """A batch plant's layout: PLANT/export/point_cloud.ply beside PLANT/runs/.../config.yml (scene elsewhere)."""
    run = plant / "runs" / "scene" / "tomato-nerf-fast" / "2026-12-15_000000"
    run.mkdir(parents=True)
    parts = "\n".join(f"    - {part}" for part in scene.resolve().parts)
    (run / "config.yml").write_text(CONFIG.format(parts=parts))
    (plant / "export").mkdir()
    shutil.copy(scene / "gt_points.ply", plant / "export" / "point_cloud.ply")
    return run


def test_a_run_folder_finds_its_exported_cloud_and_its_scene(tomato_scene, tmp_path):
    run = _plant_folder(tomato_scene, tmp_path / "plant")
    for given in (run, tmp_path / "plant"):
        found = resolve_input(given)
        assert found.cloud.resolve() == (tmp_path / "plant" / "export" / "point_cloud.ply").resolve()
        assert found.transforms == tomato_scene.resolve() / "transforms.json"
        assert found.run_dir.resolve() == run.resolve()
    (tmp_path / "plant" / "export" / "point_cloud.ply").unlink()
    assert resolve_input(run).cloud is None  # to be exported with nerfstudio's exporter
    cloud = resolve_input(tomato_scene / "gt_points.ply")
    assert cloud.kind == "cloud" and cloud.transforms == tomato_scene / "transforms.json"


def test_dataparser_frame_is_undone(tmp_path):
    rng = np.random.default_rng(0)
    rotation = rotation_to_z(np.array([0.1, 0.7, 0.7]))
    offset, scale = np.array([0.3, -0.2, 0.05]), 1.7
    transform = np.concatenate([rotation, offset[:, None]], axis=1)
    (tmp_path / "dataparser_transforms.json").write_text(json.dumps({"transform": transform.tolist(), "scale": scale}))
    scene_points = rng.normal(size=(50, 3))
    exported = scale * (scene_points @ rotation.T + offset)  # what ns-export writes without --save-world-frame
    np.testing.assert_allclose(dataparser_to_scene(exported, tmp_path), scene_points, atol=1e-12)
