"""Bad manifests: one line naming the file, the row and the problem, exit 2, nothing written."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from tests.conftest import ns_command
from tomato_nerf.batch.manifest import load_manifest
from tomato_nerf.errors import InputError


@pytest.fixture()
def scene(tmp_path: Path) -> Path:
    folder = tmp_path / "scene_a"
    folder.mkdir()
    (folder / "transforms.json").write_text("{}")
    return folder


@pytest.mark.parametrize(
    "rows, problem",
    [
        ("- {name: a, scene: scene_a}\n- {name: b, scene: missing}\n", "row 2: scene"),
        ("- {name: a, scene: scene_a, colour: red}\n", "row 1: unknown column 'colour'"),
        ("- {name: a, scene: scene_a}\n- {name: a, scene: scene_a}\n", "row 2: plant 'a' already named in row 1"),
        ("- {name: a, scene: scene_a, images: scene_a}\n", "row 1: plant 'a' needs exactly one of"),
        ("- {name: a, scene: scene_a, budget_s: -3}\n", "row 1: budget_s must be a positive"),
        ("- {name: ../a, scene: scene_a}\n", "row 1: name '../a' is not a folder name"),
        ("- {name: a, scene: scene_a, truth: nope.ply}\n", "row 1: truth"),
        ("- {name: a, scene: scene_a, method: no-such}\n", "row 1: unknown method 'no-such'"),
        ("- {name: a, scene: scene_a, plant: p1}\n", "row 1: 'plant' and 'visit' go together"),
        ("- {name: a, scene: scene_a, plant: p1, visit: monday}\n", "row 1: visit 'monday' is not a day number"),
        ("- {name: a, scene: scene_a, plant: p1, visit: 0}\n- {name: b, scene: scene_a, plant: p1, visit: 0}\n",
         "row 2: plant 'p1' visit 0 already given by 'a'"),
    ],
)
def test_bad_yaml_rows_name_file_row_and_problem(tmp_path: Path, scene: Path, rows: str, problem: str):
    """Catches a check that is missing (missing file, unknown column, duplicate id, two sources, bad budget,
    a name that escapes OUT, unknown method) or that reports the wrong row."""
    manifest = tmp_path / "plants.yaml"
    manifest.write_text(rows)
    with pytest.raises(InputError) as raised:
        load_manifest(manifest, known_methods=["tiny-nerf"])
    assert str(manifest) in str(raised.value) and problem in str(raised.value)


def test_csv_manifest_reads_relative_paths_from_its_folder(tmp_path: Path, scene: Path, monkeypatch):
    """Catches paths resolved against the working directory instead of the manifest's folder, and CSV empty
    cells read as values (an empty 'truth' must mean no truth)."""
    manifest = tmp_path / "plants.csv"
    manifest.write_text("name,scene,truth,method,budget_s\na,scene_a,,,30\n")
    monkeypatch.chdir("/")
    (spec,) = load_manifest(manifest)
    assert spec.source == scene.resolve() and spec.truth is None and spec.budget_s == 30.0 and spec.method is None


def test_cli_bad_manifest_one_line_exit_2_nothing_written(tmp_path: Path, scene: Path):
    """Catches a traceback instead of one line, a wrong exit code, or an output folder (or summary) created
    before the whole manifest was checked: row 1 is fine, row 2 is bad."""
    manifest = tmp_path / "plants.csv"
    manifest.write_text("name,scene\na,scene_a\nb,scene_a\nb,scene_a\n")
    out = tmp_path / "out"
    result = subprocess.run([ns_command("tomato-nerf"), "batch", str(manifest), "--output-dir", str(out)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 2, result.stderr
    # nerfstudio's import prints FutureWarnings (torch deprecations) before our check: not ours to silence.
    errors = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and f"{manifest}: row 3: plant 'b' already named in row 2" in errors[0], result.stderr
    assert result.stderr.strip().splitlines()[-1] == errors[0]
    assert "Traceback" not in result.stderr
    assert not out.exists()
