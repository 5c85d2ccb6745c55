"""Small synthetic plants with their truth (2 views at 16 px: only gt_points.ply and traits_truth.json matter)."""

from __future__ import annotations

from pathlib import Path

import pytest

# seeds the traits code was not tuned on (tuning used tomato 1, 3, 5 and cherry 2, 3, 7)
SCENES = {"tomato": 11, "cherry": 12}


def _scene(tmp_path_factory, kind: str) -> Path:
    from tomato_nerf.synth import make_scene

    folder = tmp_path_factory.mktemp(f"traits_{kind}") / "scene"
    return make_scene(folder, kind=kind, views=2, res=16, seed=SCENES[kind], supersample=1, gt_points=80_000).path


@pytest.fixture(scope="session")
def tomato_scene(tmp_path_factory) -> Path:
    return _scene(tmp_path_factory, "tomato")


@pytest.fixture(scope="session")
def cherry_scene(tmp_path_factory) -> Path:
    return _scene(tmp_path_factory, "cherry")
