"""The one dependency warning we hide (nerfstudio 1.1.5's cameras.py, non-tuple indexing under torch 2.14) is
hidden, and nothing else: not the same warning from another module, not another warning from that module."""

from __future__ import annotations

import subprocess
import sys
import warnings

import pytest
import torch

from tomato_nerf import warning_filters

INDEXING = warning_filters.CAMERAS_INDEXING_MESSAGE


def _generate_rays_of_nerfstudio_cameras() -> None:
    """What ns-eval / ns-export do per image: nerfstudio's own Cameras.generate_rays (torch warns in cameras.py)."""
    from nerfstudio.cameras.cameras import Cameras, CameraType

    c2w = torch.eye(4)[:3][None].repeat(2, 1, 1)
    cameras = Cameras(camera_to_worlds=c2w, fx=10.0, fy=10.0, cx=4.0, cy=4.0, width=8, height=8,
                      camera_type=CameraType.PERSPECTIVE)
    cameras.generate_rays(camera_indices=0)
    cameras.generate_rays(camera_indices=torch.zeros(5, 1, dtype=torch.long), coords=torch.rand(5, 2) * 8)


def _index_with_a_list_here() -> None:
    """The same torch warning, raised from this module."""
    table = torch.zeros(3, 3)
    table[[torch.tensor([0]), torch.tensor([1])]]


def _seen(install: bool) -> list:
    """(module file name, message) of every warning the three sources give, all shown ("always") unless hidden."""
    from nerfstudio.cameras import cameras

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if install:
            warning_filters.install()
        _generate_rays_of_nerfstudio_cameras()
        _index_with_a_list_here()
        warnings.warn_explicit("another warning of cameras.py", UserWarning, cameras.__file__, 1,
                               module="nerfstudio.cameras.cameras")
    return [(w.filename.replace("\\", "/").rsplit("/", 1)[-1], str(w.message)) for w in caught]


def test_the_cameras_indexing_warning_is_hidden_and_nothing_else():
    """Without the filter nerfstudio's cameras.py warns (so this test would notice a filter that never matches
    because torch changed its message); with it, that warning is gone while the same message from this module
    and another UserWarning from cameras.py still show."""
    before = _seen(install=False)
    assert any(name == "cameras.py" and message.startswith(INDEXING) for name, message in before), before
    after = _seen(install=True)
    assert not any(name == "cameras.py" and message.startswith(INDEXING) for name, message in after), after
    assert any(name == "test_warning_filters.py" and message.startswith(INDEXING) for name, message in after), after
    assert ("cameras.py", "another warning of cameras.py") in after


def test_install_is_idempotent():
    """Catches one filter added per import/call (the list would grow with every entry point that installs it)."""
    with warnings.catch_warnings():
        warning_filters.install()
        count = len(warnings.filters)
        warning_filters.install()
        assert len(warnings.filters) == count


@pytest.mark.slow
@pytest.mark.parametrize("importer", ["import tomato_nerf",
                                      "from nerfstudio.configs.method_configs import all_methods"])
def test_a_fresh_process_is_quiet_after_importing_the_plugin(importer):
    """Catches the filter not being installed where our entry points and every ns-* command get it: importing
    our package, or nerfstudio's method registry (which imports the plugin). A process that imports neither
    still shows the warning (so the test can fail)."""
    code = ("import warnings; warnings.simplefilter('default'); {}\n"  # nothing else here imports tomato_nerf
            "import torch\nfrom nerfstudio.cameras.cameras import Cameras, CameraType\n"
            "cameras = Cameras(camera_to_worlds=torch.eye(4)[:3][None], fx=10.0, fy=10.0, cx=4.0, cy=4.0, width=8,"
            " height=8, camera_type=CameraType.PERSPECTIVE)\n"
            "cameras.generate_rays(camera_indices=0)\n")
    quiet = subprocess.run([sys.executable, "-c", code.format(importer)], capture_output=True, text=True, timeout=300)
    loud = subprocess.run([sys.executable, "-c", code.format("pass")], capture_output=True, text=True, timeout=300)
    assert quiet.returncode == 0 and loud.returncode == 0, quiet.stderr + loud.stderr
    assert INDEXING in loud.stderr
    assert INDEXING not in quiet.stderr, quiet.stderr
