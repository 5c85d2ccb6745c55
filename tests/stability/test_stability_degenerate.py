"""Scenes that are well-formed but cannot be learned (issue 16): one line and exit 2 before any run folder,
or, when only a few frames are degenerate, a warning naming them and a run that trains.

Real ``ns-train`` subprocesses (two at a time: each costs ~20 s of CPU on this 2-core machine, the 20 runs
~3.5 min): every fatal case with tomato-nerf-fast, the issue's three with tomato-nerf and tiny-nerf, and the
partial cases training two iterations. The same ten fatal cases also run in-process (nerfstudio's own
``train.main``, ~0.4 s each) with all three methods.
The scenes are in :mod:`tests.stability.degenerate_scenes`.
"""

from __future__ import annotations

import re
import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from tests.conftest import ns_command
from tests.stability.bad_inputs import _train
from tests.stability.degenerate_scenes import FATAL, PARTIAL, copy_whole_scene, logged
from tests.stability.test_stability_bad_input import without_import_warnings

METHODS = ("tomato-nerf-fast", "tomato-nerf", "tiny-nerf")
SUBSET = ("single-frame", "same-pose", "masks-all-background")  # the issue's table
REAL_FATAL = [f"tomato-nerf-fast {name}" for name in FATAL] + [
    f"{method} {name}" for method in ("tomato-nerf", "tiny-nerf") for name in SUBSET
]
REAL_PARTIAL = [f"tomato-nerf-fast {name}" for name in PARTIAL] + ["tiny-nerf a-few-empty-masks"]


def test_the_issue_table_and_six_more():
    assert {"single-frame", "same-pose", "masks-all-background"} <= set(FATAL) and len(FATAL) >= 9
    assert len(PARTIAL) >= 3


def selected(request, test_name: str) -> list:
    """The parameters of ``test_name`` this session runs (so ``-k`` starts only the runs it needs)."""
    return [item.callspec.params["key"] for item in request.session.items
            if getattr(item, "originalname", None) == test_name and hasattr(item, "callspec")]


@pytest.fixture(scope="module")
def real_runs(request, tiny_plant_scene: Path, tmp_path_factory):
    """Build each selected case, then run the real ``ns-train`` commands two at a time."""
    jobs = {}
    for test_name, table in (("test_real_ns_train_refuses", FATAL), ("test_real_ns_train_warns_and_trains", PARTIAL)):
        for key in selected(request, test_name):
            method, name = key.split()
            tmp = tmp_path_factory.mktemp(f"{method}_{name}")
            scene = copy_whole_scene(tiny_plant_scene, tmp)
            names, says = table[name](scene)
            jobs[key] = (names, says, tmp / "runs", _train(method, scene, tmp))

    def run(key):
        return subprocess.run([ns_command("ns-train"), *jobs[key][3]], capture_output=True, text=True, timeout=400)

    with ThreadPoolExecutor(max_workers=2) as pool:
        results = dict(zip(jobs, pool.map(run, jobs)))
    return {key: (*jobs[key][:3], results[key]) for key in jobs}


@pytest.mark.slow
@pytest.mark.parametrize("key", REAL_FATAL)
def test_real_ns_train_refuses(key: str, real_runs):
    names, says, runs, result = real_runs[key]
    assert result.returncode == 2, result.stderr[-2000:]
    lines = without_import_warnings(result.stderr)
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    assert names in lines[0] and re.search(says, lines[0]), lines[0]
    assert "Traceback" not in result.stdout + result.stderr
    assert not runs.exists(), "a run folder was written"


@pytest.mark.slow
@pytest.mark.parametrize("key", REAL_PARTIAL)
def test_real_ns_train_warns_and_trains(key: str, real_runs):
    names, says, runs, result = real_runs[key]
    assert result.returncode == 0, result.stderr[-3000:]
    text = logged(result.stdout)
    warning = re.search(r"warning: (.*?)training goes on|warning: (.*?)no viewpoint", text)
    assert warning and names in warning.group(0) and re.search(says, warning.group(0)), text[-3000:]
    configs = list(runs.rglob("config.yml"))
    assert len(configs) == 1 and list(configs[0].parent.glob("nerfstudio_models/step-*.ckpt"))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("name", sorted(FATAL))
def test_ns_train_refuses_in_process(name: str, method: str, tiny_plant_scene: Path, tmp_path: Path, capsys):
    """nerfstudio's own entry point in this process (the import paid once): every case, every method."""
    import tyro
    from nerfstudio.configs.method_configs import AnnotatedBaseConfigUnion
    from nerfstudio.scripts import train

    scene = copy_whole_scene(tiny_plant_scene, tmp_path)
    names, says = FATAL[name](scene)
    config = tyro.cli(AnnotatedBaseConfigUnion, args=_train(method, scene, tmp_path))
    with pytest.raises(SystemExit) as raised:
        train.main(config)
    assert raised.value.code == 2
    captured = capsys.readouterr()
    lines = without_import_warnings(captured.err)
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    assert names in lines[0] and re.search(says, lines[0]), lines[0]
    assert "Traceback" not in captured.out + captured.err
    assert not (tmp_path / "runs").exists()
