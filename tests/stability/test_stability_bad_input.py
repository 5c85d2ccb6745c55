"""Bad input to every command: one clear line naming the file and the problem, a non-zero exit, no
traceback, and the output folder left exactly as it was (nothing half-written).

The table rows are in :mod:`tests.stability.bad_inputs`. ``ns-train`` cases run nerfstudio's own
entry point in this process (``tyro`` parse of the real argv + ``nerfstudio.scripts.train.main``): a
fresh ``ns-train`` costs ~13 s of imports; three real subprocesses (two ``ns-train``, one ``tomato-nerf``)
check that what a user sees at the terminal is the same one line.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import ns_command
from tests.stability.bad_inputs import NS_TRAIN_CASES, TOMATO_NERF_CASES, Case, snapshot

MIN_CASES = 25


def test_the_table_has_at_least_25_cases_over_all_six_commands():
    assert len(NS_TRAIN_CASES) + len(TOMATO_NERF_CASES) >= MIN_CASES
    commands = {name.split("/")[0] for name in [*NS_TRAIN_CASES, *TOMATO_NERF_CASES]}
    assert commands == {"tiny-nerf", "tomato-nerf", "synth", "process-data", "compare", "demo"}


def check_message(case: Case, message: str, output_text: str) -> None:
    """One non-empty line, naming the file, saying the problem; no traceback anywhere."""
    lines = [line for line in message.splitlines() if line.strip()]
    assert len(lines) == 1, f"expected one line, got {lines}"
    assert case.names in lines[0], f"{case.names!r} not named in: {lines[0]}"
    assert re.search(case.says, lines[0]), f"{case.says!r} not in: {lines[0]}"
    assert "Traceback" not in output_text


def watched(case: Case) -> dict:
    state = snapshot(case.output)
    for path in case.extra_watch:
        state.update(snapshot(path))
    return state


@pytest.fixture(scope="module")
def good_scene(tiny_plant_scene: Path) -> Path:
    return tiny_plant_scene


@pytest.mark.parametrize("name", sorted(NS_TRAIN_CASES))
def test_ns_train_bad_input(name: str, good_scene: Path, tmp_path: Path, capsys):
    import tyro
    from nerfstudio.configs.method_configs import AnnotatedBaseConfigUnion
    from nerfstudio.scripts import train

    case = NS_TRAIN_CASES[name](tmp_path, good_scene)
    before = watched(case)
    config = tyro.cli(AnnotatedBaseConfigUnion, args=case.argv)
    with pytest.raises(SystemExit) as raised:
        train.main(config)
    # the boundary in TomatoTrainerConfig.save_config prints the InputError as one line and exits 2
    assert raised.value.code == 2
    captured = capsys.readouterr()
    errors = without_import_warnings(captured.err)
    assert len(errors) == 1 and errors[0].startswith("error: "), errors
    check_message(case, errors[0], captured.out + captured.err)
    assert watched(case) == before, "the output folder changed"


@pytest.mark.parametrize("name", sorted(TOMATO_NERF_CASES))
def test_tomato_nerf_bad_input(name: str, good_scene: Path, tmp_path: Path, capsys, monkeypatch):
    from tomato_nerf import cli

    case = TOMATO_NERF_CASES[name](tmp_path, good_scene)
    before = watched(case)
    monkeypatch.setattr(sys, "argv", ["tomato-nerf", *case.argv])
    with pytest.raises(SystemExit) as raised:
        cli.entrypoint()
    captured = capsys.readouterr()
    assert raised.value.code == 2, captured.err
    errors = [line for line in captured.err.splitlines() if line.strip()]
    assert len(errors) == 1 and errors[0].startswith("error: "), errors
    check_message(case, errors[0], captured.out + captured.err)
    assert watched(case) == before, "the output folder changed"


# ------------------------------------------------------------------------------------------ real commands
REAL = {
    "ns-train": ["tiny-nerf/missing-transforms", "tomato-nerf/non-rigid-pose"],
    "tomato-nerf": ["compare/empty-cloud"],
}


@pytest.fixture(scope="module")
def real_runs(good_scene: Path, tmp_path_factory):
    """Start the real commands side by side (their imports dominate), then collect them."""
    runs = []
    for program, names in REAL.items():
        table = NS_TRAIN_CASES if program == "ns-train" else TOMATO_NERF_CASES
        for name in names:
            tmp = tmp_path_factory.mktemp(name.replace("/", "_"))
            case = table[name](tmp, good_scene)
            before = watched(case)
            process = subprocess.Popen(
                [ns_command(program), *case.argv], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
            )
            runs.append((program, name, case, before, process))
    results = {}
    for program, name, case, before, process in runs:
        out, err = process.communicate(timeout=240)
        results[f"{program} {name}"] = (case, before, process.returncode, out, err)
    return results


WARNING_LINE = re.compile(r"^\S+:\d+: \w*Warning: ")


def without_import_warnings(err: str) -> list:
    """stderr lines, less Python warnings (a ``file:line: XWarning: ...`` line and its indented source line).

    nerfstudio 1.1.5 on torch 2.14 prints deprecation warnings at import, on every ``ns-train`` run.
    """
    lines, skip_source = [], False
    for line in err.splitlines():
        if WARNING_LINE.match(line):
            skip_source = True
            continue
        if skip_source and line.startswith(" "):
            skip_source = False
            continue
        skip_source = False
        if line.strip():
            lines.append(line)
    return lines


@pytest.mark.parametrize("key", [f"{p} {n}" for p, names in REAL.items() for n in names])
def test_real_command_prints_one_line_and_exits_non_zero(key: str, real_runs):
    case, before, returncode, out, err = real_runs[key]
    assert returncode == 2
    lines = without_import_warnings(err)
    assert len(lines) == 1, f"stderr: {err}"
    check_message(case, lines[0], out + err)
    assert watched(case) == before
