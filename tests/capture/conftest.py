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
