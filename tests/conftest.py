"""Fixtures shared by the whole suite: paths to the shared real scenes and a tiny synthetic plant scene."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
VENV_BIN = Path(os.environ.get("VIRTUAL_ENV", REPO / ".venv")) / "bin"


def ns_command(name: str) -> str:
    """Path of an installed console script (ns-train, tomato-nerf, ...) of this environment."""
    candidate = VENV_BIN / name
    return str(candidate) if candidate.exists() else name


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.exists():
        pytest.skip(f"the shared real scenes are not on this machine ({SHARED_DATA})")
    return SHARED_DATA


@pytest.fixture(scope="session")
def tiny_plant_scene(tmp_path_factory) -> Path:
    """A 32 x 32, 16-view synthetic tomato scene with masks, depth and the true surface (~1 s)."""
    from tomato_nerf.synth import make_scene

    return make_scene(tmp_path_factory.mktemp("tiny_plant") / "scene", kind="tomato", views=16, res=32, seed=0).path


@pytest.fixture(scope="session")
def near_plant_scene(tmp_path_factory) -> Path:
    """A 64 x 64, 24-view synthetic tomato before a near background (floor, walls, neighbours; ~5 s)."""
    from tomato_nerf.synth import make_scene

    return make_scene(
        tmp_path_factory.mktemp("near_plant") / "scene", kind="tomato", views=24, res=64, seed=5, supersample=1,
        gt_points=2000, background="near",
    ).path
