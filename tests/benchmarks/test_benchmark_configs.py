"""configs/benchmarks/*.yaml: read into dataclasses, a bad key or value is one line naming the file, and the
command line overrides a block's budget."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from benchmarks import capture_conditions
from benchmarks.__main__ import BenchmarksCommand, plan_blocks
from benchmarks.scenes import SCENES_YAML, ScenesConfig, load_scenes
from benchmarks.suite import SUITE_YAML, SuiteConfig, blocks, load_suite, run_key
from benchmarks.yaml_config import load
from tomato_nerf.errors import InputError

REPO = Path(__file__).resolve().parents[2]


def test_the_suite_file_gives_the_runs_in_order_with_typed_overrides():
    """A loader that kept YAML ints where a float is meant, or lost a block's default, would change the run keys
    (and so re-run finished runs): the ablation keys must hold float budgets and float/bool overrides."""
    by_name = {b.name: b for b in blocks()}
    assert list(by_name) == ["step", "equal-10min", "ablation", "long", "coverage", "citrus", "multiscale", "background", "traits", "chain", "chain-traits", "chain-traits-release", "traits-tuning", "traits-budgets"]
    background = by_name["background"].runs
    assert [(r.method, r.scene, r.tag) for r in background][:3] == [
        ("tomato-nerf-fast", "synth-tomato-near-128", "near-auto"),
        ("tomato-nerf-fast", "synth-tomato-128", "infinity-auto"),
        ("nerfacto", "synth-tomato-near-128", "near-nerfacto"),
    ]
    assert background[3].overrides == (("background_model", "direction"),)
    ablation = by_name["ablation"].runs
    assert [r.tag for r in ablation][:2] == ["ablation/full", "ablation/silhouette-off"]
    assert all(r.budget_s == 300.0 and isinstance(r.budget_s, float) and r.method == "tomato-nerf-fast" for r in ablation)
    assert dict(ablation[1].overrides) == {"silhouette_loss_mult": 0.0} and isinstance(ablation[1].overrides[0][1], float)
    assert dict(ablation[4].overrides) == {"datamanager.multiscale": False}
    coverage = by_name["coverage"].runs
    assert len(coverage) == 4 * 5 + 4 and coverage[0].label == "tiny-nerf on synth-tomato-128, 150 s"
    assert all(r.method == "nerfacto" for r in coverage[20:]) and "synth-tomato-128" not in {r.scene for r in coverage[20:]}
    assert by_name["coverage"].description == "every method on every scene at 150 s"
    assert set(load_scenes().scenes) >= {r.scene for b in by_name.values() for r in b.runs}
    # a block's export size reaches run_one but is not part of a run's identity (finished runs stay finished)
    traits = by_name["traits"].runs
    assert all(r.export_points == 100_000 for r in traits) and all(r.export_points is None for r in ablation)
    assert traits[0].key == run_key("tomato-nerf-fast", "synth-tomato-256-s21", 600.0, {}, "traits")
    assert load_scenes().scenes[traits[2].scene].seed == 22
    (chain_traits,) = by_name["chain-traits"].runs  # issue 26: the marker capture's tuning seed only, traits on 100k points
    assert (chain_traits.method, chain_traits.scene, chain_traits.budget_s) == ("tomato-nerf-fast", "capture-marker-down20-s301", 600.0)
    assert chain_traits.results == "chain_traits.jsonl" and chain_traits.export_points == 100_000
    (release,) = by_name["chain-traits-release"].runs  # the same chain on the sweep's first release seed
    assert release.scene == f"capture-marker-down20-s{capture_conditions.SPLITS['release'][0]}"
    assert (release.method, release.budget_s, release.results) == ("tomato-nerf-fast", 600.0, "chain_traits.jsonl")


@pytest.mark.parametrize(
    "change, where",
    [
        (lambda d: d["blocks"][2].update(budgett=300), "blocks[2].budgett: unknown key"),
        (lambda d: d["blocks"][2].update(budget_s="five minutes"), "blocks[2].budget_s: expected a number"),
        (lambda d: d["blocks"][2]["runs"][1]["overrides"].update(silhouette_loss_mult=[0]), "blocks[2].runs[1].overrides.silhouette_loss_mult"),
        (lambda d: d["blocks"][0].update(kind="steps"), "blocks[0].kind: 'steps' is not one of"),
        (lambda d: d.pop("methods"), "missing key 'methods'"),
    ],
)
def test_a_bad_key_or_value_in_the_suite_file_names_the_file_and_the_key(tmp_path, change, where):
    data = yaml.safe_load(SUITE_YAML.read_text())
    change(data)
    path = tmp_path / "suite.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(InputError) as caught:
        load(SuiteConfig, path)
    message = str(caught.value)
    assert message.startswith(f"{path}: ") and where in message and "\n" not in message


def test_a_bad_scene_value_names_the_scenes_file(tmp_path):
    path = tmp_path / "scenes.yaml"
    path.write_text(SCENES_YAML.read_text().replace("kind: fern", "kind: llff"))
    with pytest.raises(InputError, match=r"scenes\.fern\.kind: 'llff' is not one of"):
        load(ScenesConfig, path)


def test_the_command_line_says_a_bad_suite_file_in_one_line(tmp_path):
    """Through the real command: exit code 2 and one line on stderr, no traceback."""
    path = tmp_path / "suite.yaml"
    path.write_text(SUITE_YAML.read_text().replace("    results: ablation.jsonl\n", "    results: ablation.jsonl\n    rays_per_s: 3\n"))
    done = subprocess.run([sys.executable, "-m", "benchmarks", "--dry-run", "--suite", str(path)], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == [done.stderr.strip()] and "Traceback" not in done.stderr
    assert str(path) in done.stderr and "blocks[2].rays_per_s: unknown key" in done.stderr


def test_tyro_flags_override_the_suite_files_budgets_and_add_overrides(tmp_path):
    """--coverage-budget replaces the YAML's 150 s in every coverage run (and its description); an ad-hoc grid's
    --overrides reach every run's key. A flag that did not reach the plan would resume the wrong runs."""
    import tyro

    args = tyro.cli(BenchmarksCommand, args=["--blocks", "coverage", "--coverage-budget", "60", "--results-dir", str(tmp_path)])
    (coverage,) = plan_blocks(args)
    assert {r.budget_s for r in coverage.runs} == {60.0} and coverage.description.endswith("at 60 s")
    assert load_suite().blocks[4].budget_s == 150.0  # the file's dataclass is not changed by the flag

    args = tyro.cli(BenchmarksCommand, args=["--methods", "tomato-nerf-fast", "--scenes", "fern", "--budgets", "150",
                                             "--overrides", "distortion_loss_mult", "0.002", "datamanager.multiscale", "False"])
    ((run,),) = [b.runs for b in plan_blocks(args)]
    assert dict(run.overrides) == {"distortion_loss_mult": 0.002, "datamanager.multiscale": False}
    assert run.override_args() == ["--overrides", "datamanager.multiscale", "False", "distortion_loss_mult", "0.002"]

    with pytest.raises(InputError, match="unknown blocks"):
        plan_blocks(tyro.cli(BenchmarksCommand, args=["--blocks", "nope"]))


def test_every_scene_names_its_world_and_its_release_scenes_are_those_of_their_source():
    from benchmarks.cycles_world.catalogue import load_catalogue

    scenes, cycles = load_scenes().scenes, load_catalogue().scenes
    assert {spec.world for spec in scenes.values()} <= {"synth", "nerf-synthetic", "real", "cycles"}
    assert scenes["fern"].world == "real" and scenes["lego-100"].world == "nerf-synthetic"
    release = {name for name, spec in scenes.items() if spec.split == "release"}
    synth_release = {name for name in release if scenes[name].kind == "capture"}
    assert synth_release == {f"capture-marker-down20-s{capture_conditions.SPLITS['release'][0]}"}
    for name, spec in scenes.items():  # a Cycles scene is release exactly when the Cycles catalogue says so
        if spec.kind == "cycles":
            assert spec.world == "cycles" and spec.split == cycles[spec.capture].split
