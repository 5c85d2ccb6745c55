"""Shared tiny scenes and data managers for the data tests (built once per session)."""

from __future__ import annotations

import warnings

import pytest

from tests.data.data_scene_factory import lego_dir, make_sphere_scene


def build_datamanager(path, **overrides):
    from nerfstudio.data.dataparsers.nerfstudio_dataparser import NerfstudioDataParserConfig

    from tomato_nerf.data.multiscale_datamanager import TomatoDataManagerConfig

    load_points = overrides.pop("load_3D_points", False)
    config = TomatoDataManagerConfig(
        data=path, dataparser=NerfstudioDataParserConfig(load_3D_points=load_points), **overrides
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return config.setup(device="cpu", test_mode="val")


@pytest.fixture(scope="session")
def rgba_sphere_scene(tmp_path_factory):
    return make_sphere_scene(tmp_path_factory.mktemp("sphere_rgba") / "scene", mode="rgba")


@pytest.fixture(scope="session")
def rgba_sphere_dm(rgba_sphere_scene):
    return build_datamanager(rgba_sphere_scene)


@pytest.fixture(scope="session")
def masked_sphere_scene(tmp_path_factory):
    return make_sphere_scene(tmp_path_factory.mktemp("sphere_masks") / "scene", mode="masks")


@pytest.fixture(scope="session")
def masked_sphere_dm(masked_sphere_scene):
    return build_datamanager(masked_sphere_scene)


@pytest.fixture(scope="session")
def rgb_sphere_scene_with_ply(tmp_path_factory):
    return make_sphere_scene(tmp_path_factory.mktemp("sphere_rgb") / "scene", mode="rgb", with_ply=True)


@pytest.fixture(scope="session")
def lego32_scene(tmp_path_factory):
    source = lego_dir()
    if source is None:
        pytest.skip("../shared/data/lego400 is absent (the shared NeRF-synthetic lego scene)")
    from tomato_nerf.data.blender_scene import blender_to_nerfstudio

    out = tmp_path_factory.mktemp("lego32") / "scene"
    return blender_to_nerfstudio(source, out, 32, max_frames={"train": 12, "val": 2, "test": 2})
