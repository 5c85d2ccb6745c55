"""The tuned values: an override given to `tomato-nerf traits` changes what runs and what traits.json says ran."""

from __future__ import annotations

import json
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np
import pytest
import tyro

from tomato_nerf.point_cloud_io import write_ply
from tomato_nerf.traits.command import Traits
from tomato_nerf.traits.options import TraitsOptions


def _plant(folder: Path) -> Path:
    """A stem, a 60 mm red fruit and a 12 mm light-green ball (a sunlit leaf patch), in a metric scene."""
    rng = np.random.default_rng(4)

    def ball(centre, radius, n):
        unit = rng.normal(size=(n, 3))
        return np.asarray(centre) + radius * unit / np.linalg.norm(unit, axis=1, keepdims=True)

    stem = np.stack([rng.normal(0, 0.002, 4000), rng.normal(0, 0.002, 4000), rng.uniform(0, 0.8, 4000)], axis=1)
    red, small = ball([0.12, 0.0, 0.45], 0.03, 3000), ball([-0.12, 0.05, 0.55], 0.006, 400)
    colours = np.concatenate([np.tile([0.15, 0.35, 0.1], (len(stem), 1)), np.tile([0.8, 0.1, 0.05], (len(red), 1)),
                              np.tile([0.55, 0.8, 0.35], (len(small), 1))])
    folder.mkdir()
    write_ply(folder / "cloud.ply", np.concatenate([stem, red, small]), (255 * colours).astype(np.uint8))
    (folder / "transforms.json").write_text(json.dumps(
        {"frames": [], "metric_scale": {"metres_per_unit": 1.0, "uncertainty": 0.0, "source": "test"}}))
    return folder / "cloud.ply"


def _traits(cloud: Path, output: Path, *overrides: str) -> dict:
    command = tyro.cli(Traits, args=[str(cloud), "--output-dir", str(output), *overrides])
    return command.main()


@pytest.mark.parametrize("override, stages, default_text, text", [
    (("--green.min-diameter-m", "0.01"), ["green", "red"], "green fruit kept from 15 mm", "green fruit kept from 10 mm"),
    (("--segmentation.ripening-min-chroma", "90"), [], "chroma >= 40, L* >= 20", "chroma >= 90, L* >= 20"),
])
def test_an_override_changes_the_fruit_and_the_method_text(tmp_path, override, stages, default_text, text):
    """A smaller green floor keeps the 12 mm ball; a ripening chroma above the red fruit's loses the red fruit; each
    time traits.json's method text and options say so, and with the defaults they say the defaults."""
    cloud = _plant(tmp_path / "plant")
    default = _traits(cloud, tmp_path / "default")
    changed = _traits(cloud, tmp_path / "changed", *override)
    colours = {name: sorted(f["usda_stage"] for f in data["fruit"]) for name, data in (("default", default),
                                                                                       ("changed", changed))}
    assert colours["default"] == ["red"]
    assert colours["changed"] == stages
    estimates = {name: " ".join(data["estimates"].values()) for name, data in (("default", default), ("changed", changed))}
    assert default_text in estimates["default"] and text not in estimates["default"]
    assert text in estimates["changed"] and default_text not in estimates["changed"]
    stage, name = override[0][2:].replace("-", "_").split(".")
    assert default["options"] == json.loads(json.dumps(asdict(TraitsOptions())))
    assert changed["options"][stage][name] == float(override[1])
    written = json.loads((tmp_path / "changed" / "traits.json").read_text())
    assert written["estimates"] == changed["estimates"] and written["options"] == changed["options"]


def test_every_tuned_value_is_a_documented_frozen_option_on_the_command_line(capsys):
    """Each stage is frozen, each field carries a one-line docstring, and `tomato-nerf traits --help` lists them."""
    import dataclasses

    options = TraitsOptions()
    with pytest.raises(dataclasses.FrozenInstanceError):
        options.fruit.inlier_band = 0.2  # type: ignore[misc]
    with pytest.raises(SystemExit):
        tyro.cli(Traits, args=["--help"])
    shown = capsys.readouterr().out
    for stage in fields(options):
        for option in fields(getattr(options, stage.name)):
            flag = f"--{stage.name}.{option.name}".replace("_", "-")
            assert flag in shown, flag
            line = shown[shown.index(flag):].split("(default:")[0]
            assert len(line.split()) > 4, f"{flag} has no description"
