"""The rendered tomato orbit shared by the capture tests (rendered once per session, ~45 s on 2 busy cores)."""

from __future__ import annotations

import pytest

ORBIT_VIEWS, ORBIT_RES = 32, 320
"""The smallest orbit measured to register every view with sub-degree errors (24 views register 18)."""


@pytest.fixture(scope="session")
def orbit_scene(tmp_path_factory):
    """make_scene's tomato orbit (no poses are given to process-data; its transforms.json is the truth)."""
    from tomato_nerf.synth import make_scene

    return make_scene(
        tmp_path_factory.mktemp("orbit") / "tomato", kind="tomato", views=ORBIT_VIEWS, res=ORBIT_RES, seed=0, gt_points=2000
    )


GREENHOUSE_VIEWS, GREENHOUSE_RES, GREENHOUSE_SEED = 28, 224, 7
"""The small greenhouse captures of the pose-check and mask tests (supersample 1: ~15-25 s to render)."""
_greenhouse_runs: dict = {}


def greenhouse_run(texture: str, folder, elevation_deg: float = 10.0) -> tuple:
    """(synth scene, process-data output, completed process) of a greenhouse capture, once per session, texture and
    camera pitch (degrees down at the plant; 10: make_scene's level-ish orbit).

    process-data runs as a user runs it (the CLI in a subprocess): default masks for the random texture (the
    mask tests score them), none for the regular one (it is refused at SfM)."""
    import subprocess
    import sys

    from tomato_nerf.synth import make_scene

    key = (texture, elevation_deg)
    if key not in _greenhouse_runs:
        name = texture if elevation_deg == 10.0 else f"{texture}_down{elevation_deg:g}"
        scene = make_scene(
            folder / name, kind="tomato", views=GREENHOUSE_VIEWS, res=GREENHOUSE_RES, seed=GREENHOUSE_SEED,
            supersample=1, gt_points=2000, background="near", background_texture=texture, elevation_deg=elevation_deg,
        )
        output = folder / f"{name}_out"
        masks = [] if texture == "random" else ["--mask-method", "none"]
        result = subprocess.run(
            [sys.executable, "-m", "tomato_nerf.cli", "process-data", "images", "--data", str(scene.path / "images"),
             "--output-dir", str(output), *masks, "--no-sparse-depth", "--pyramid", "--affine-features", "False",
             "--num-threads", "1"],
            capture_output=True, text=True, timeout=400,
        )
        _greenhouse_runs[key] = (scene, output, result)
    return _greenhouse_runs[key]


@pytest.fixture(scope="session")
def greenhouse_folder(tmp_path_factory):
    return tmp_path_factory.mktemp("greenhouse")
