"""What ``tomato-nerf traits`` was given, resolved to a coloured cloud in the scene's frame and the scene's
``transforms.json`` (cameras -> up axis, ``metric_scale`` -> units).

Accepted: a cloud file (PLY; a synth scene's ``gt_points.ply`` finds its ``transforms.json`` beside it), a synth
/ process-data scene folder (its ``gt_points.ply``), a demo or batch plant folder (``export/point_cloud.ply`` and
``runs/**/config.yml``), or a trained run folder (``config.yml``: its cloud is exported with nerfstudio's
exporter in the scene's frame, ``--save-world-frame``). A cloud exported in the dataparser's frame (ns-export
without ``--save-world-frame``) is mapped back with the run's ``dataparser_transforms.json``:
``p_scene = R^T (p / s - t)`` for ``p = s (R p_scene + t)``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from tomato_nerf.errors import InputError

CLOUD_SUFFIXES = (".ply",)


@dataclass(frozen=True)
class TraitsInput:
    kind: str
    """'cloud', 'scene', 'plant folder' or 'run'."""
    cloud: Optional[Path]
    """None: a run whose cloud must be exported first."""
    transforms: Optional[Path]
    run_dir: Optional[Path] = None


def _plain_yaml(text: str):
    """config.yml as plain dicts and lists: nerfstudio writes Python objects (``!!python/object:...`` tags); read
    without constructing them, so no nerfstudio import is needed and a run whose classes have moved since still
    reads. A ``pathlib.PosixPath`` comes out as the list of its parts."""
    import yaml

    class PlainLoader(yaml.SafeLoader):
        pass

    def construct(loader, suffix, node):
        if isinstance(node, yaml.MappingNode):
            return loader.construct_mapping(node, deep=True)
        if isinstance(node, yaml.SequenceNode):
            return loader.construct_sequence(node, deep=True)
        return loader.construct_scalar(node)

    PlainLoader.add_multi_constructor("tag:yaml.org,2002:python/", construct)
    return yaml.load(text, Loader=PlainLoader)


def _run_data(config_path: Path) -> Optional[Path]:
    """The scene folder a nerfstudio run was trained on (config.yml's ``pipeline.datamanager.data``)."""
    try:
        config = _plain_yaml(config_path.read_text())
    except Exception as error:  # a damaged or foreign YAML: said in one line
        raise InputError(f"cannot read the run's config.yml ({type(error).__name__})", path=config_path) from None
    manager = (config.get("pipeline") or {}).get("datamanager") or {} if isinstance(config, dict) else {}
    for data in (manager.get("data"), (manager.get("dataparser") or {}).get("data")):
        if isinstance(data, list) and data:
            data = Path(*map(str, data))
        if isinstance(data, (str, Path)) and str(data):
            data = Path(data)
            return data.parent if data.suffix == ".json" else data
    return None


def run_method(config_path: Path) -> str:
    """The method a run was trained with (config.yml's ``method_name``), '' when it does not say."""
    try:
        config = _plain_yaml(Path(config_path).read_text())
    except Exception:
        return ""
    return str(config.get("method_name", "")) if isinstance(config, dict) else ""


def _transforms_of(folder: Optional[Path]) -> Optional[Path]:
    if folder is None:
        return None
    candidate = folder / "transforms.json"
    return candidate if candidate.is_file() else None


def _scene_option(scene: Path) -> tuple[Optional[Path], Optional[Path]]:
    """(transforms.json, run folder) of a ``--scene`` option: a scene folder, its transforms.json, or a run."""
    if scene.is_file() and scene.name == "transforms.json":
        return scene, None
    if (scene / "config.yml").is_file():
        transforms = _transforms_of(_run_data(scene / "config.yml"))
        if transforms is None:
            raise InputError("the run's scene folder has no transforms.json", path=scene, fix="give --scene SCENE_FOLDER")
        return transforms, scene
    transforms = _transforms_of(scene)
    if transforms is None:
        raise InputError("--scene is not a scene folder (no transforms.json), a transforms.json or a run folder", path=scene)
    return transforms, None


def resolve_input(path: Path, scene: Optional[Path] = None) -> TraitsInput:
    """Raise :class:`InputError` for a path that is none of the accepted inputs."""
    path = Path(path)
    if not path.exists():
        raise InputError("does not exist", path=path, fix="give a point cloud (.ply), a scene, a demo output or a run folder")
    scene_transforms, scene_run = _scene_option(Path(scene)) if scene is not None else (None, None)
    if path.is_file():
        if path.suffix.lower() not in CLOUD_SUFFIXES:
            raise InputError(f"unsupported point cloud type '{path.suffix}'", path=path, fix="give a .ply point cloud")
        return TraitsInput("cloud", path, scene_transforms or _transforms_of(path.parent), scene_run)
    if (path / "config.yml").is_file():
        transforms = scene_transforms or _transforms_of(_run_data(path / "config.yml"))
        return TraitsInput("run", _exported_cloud_of_run(path), transforms, path)
    if (path / "export" / "point_cloud.ply").is_file() and (path / "runs").is_dir():
        configs = sorted((path / "runs").rglob("config.yml"))
        # the demo keeps its scene beside the run (PLANT/scene); a batch plant names its scene in the run's config
        transforms = scene_transforms or _transforms_of(path / "scene") or (
            _transforms_of(_run_data(configs[0])) if configs else None)
        return TraitsInput("plant folder", path / "export" / "point_cloud.ply", transforms, configs[0].parent if configs else None)
    if (path / "gt_points.ply").is_file() and (path / "transforms.json").is_file():
        return TraitsInput("scene", path / "gt_points.ply", scene_transforms or path / "transforms.json")
    raise InputError(
        "is not a point cloud, a scene folder (gt_points.ply), a demo/batch plant folder (export/point_cloud.ply) "
        "or a trained run folder (config.yml)", path=path,
    )


def _exported_cloud_of_run(run_dir: Path) -> Optional[Path]:
    """The cloud the demo / batch exported for this run (``PLANT/export/point_cloud.ply`` beside ``PLANT/runs``)."""
    for ancestor in run_dir.resolve().parents:
        if ancestor.name == "runs":
            cloud = ancestor.parent / "export" / "point_cloud.ply"
            return cloud if cloud.is_file() else None
    return None


def dataparser_transform(run_dir: Path) -> tuple[np.ndarray, np.ndarray, float]:
    """(R, t, s) of a run's ``dataparser_transforms.json``: ``p = s (R p_scene + t)``."""
    path = Path(run_dir) / "dataparser_transforms.json"
    try:
        meta = json.loads(path.read_text())
        transform = np.asarray(meta["transform"], dtype=np.float64)
        scale = float(meta["scale"])
    except (OSError, ValueError, KeyError) as error:
        raise InputError(f"cannot read the run's dataparser transform ({type(error).__name__})", path=path) from None
    return transform[:3, :3], transform[:3, 3], scale


def dataparser_to_scene(points: np.ndarray, run_dir: Path) -> np.ndarray:
    """Map points from a run's dataparser frame to its scene's frame (``dataparser_transforms.json``)."""
    rotation, offset, scale = dataparser_transform(run_dir)
    return (points / scale - offset) @ rotation
