"""`tomato-nerf growth`: visits of one plant registered on the stem's foot and a yaw, fruit followed across them."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tomato_nerf.synth.growth import grown_plant
from tomato_nerf.synth.truth import plant_truth
from tomato_nerf.traits.growth import GrowthOptions, follow_fruit, interval_summary, visit_from_traits


def _traits_of_visit(age: float, yaw_deg: float, shift, seed: int = 5, noise: float = 0.004) -> tuple:
    """A traits.json as `tomato-nerf traits` writes it for the grown plant at ``age``, seen by a capture whose frame is
    turned by ``yaw_deg`` and shifted by ``shift`` (x, y), centres measured within ``noise`` m; and the fruit's keys."""
    truth = plant_truth(grown_plant("tomato", seed, age))
    rng = np.random.default_rng(int(age))
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))

    def seen(point):
        x, y, z = point
        return [c * x - s * y + shift[0], s * x + c * y + shift[1], z]

    fruit = []
    for f in truth["fruit"]:
        x, y, z = np.array(seen(f["centre"])) + rng.normal(scale=noise, size=3)
        fruit.append({"x_m": x, "y_m": y, "height_m": z, "equatorial_diameter_mm": 1000 * f["equatorial_diameter"],
                      "usda_stage": f["usda_stage"]})
    structure = truth["structure"]
    traits = {"units": {"metric": True}, "plant": {"height_m": truth["plant_height"]}, "fruit": fruit,
              "truss_count": truth["truss_count"],
              "structure": {"stem_base_m": seen([0.0, 0.0, 0.15]), "stem_length_m": structure["main_stem_length"],
                            "leaf_count_long": structure["leaf_count_long"]}}
    return traits, [f["key"] for f in truth["fruit"]], truth


def test_two_visits_a_week_apart_in_frames_turned_and_shifted_match_their_fruit():
    (before, keys_before, truth_before) = _traits_of_visit(44.0, 0.0, (0.0, 0.0))
    (after, keys_after, truth_after) = _traits_of_visit(51.0, 137.0, (0.3, -0.2))
    record = follow_fruit([visit_from_traits("day 0", before), visit_from_traits("day 7", after)], GrowthOptions())
    summary = interval_summary(record, 0)
    assert summary["yaw_deg"] == pytest.approx(360.0 - 137.0, abs=2.0)
    common = set(keys_before) & set(keys_after)
    assert len(common) >= 5
    right = sum(keys_before[i] == keys_after[j] for i, j in record.intervals[0].pairs)
    wrong = len(record.intervals[0].pairs) - right
    assert right >= 0.9 * len(common) and wrong == 0
    diameters = {f["key"]: f["equatorial_diameter"] for f in truth_before["fruit"]}
    for (i, j), pair in zip(record.intervals[0].pairs, summary["fruit"]):
        true_increase = 1000 * (truth_after["fruit"][j]["equatorial_diameter"] - diameters[keys_after[j]])
        assert pair["diameter_after_mm"] - pair["diameter_before_mm"] == pytest.approx(true_increase, abs=2.0)
    assert summary["head_growth_m"] == pytest.approx(
        truth_after["structure"]["main_stem_length"] - truth_before["structure"]["main_stem_length"], abs=1e-3)
    assert summary["fruit_gone"] == len(keys_before) - right and summary["fruit_new"] == len(keys_after) - right


def test_the_command_writes_growth_json_and_png_and_refuses_relative_units(tmp_path: Path):
    for day, (age, yaw) in enumerate(((44.0, 0.0), (51.0, 40.0), (58.0, 80.0))):
        traits, _, _ = _traits_of_visit(age, yaw, (0.1 * day, 0.0))
        (tmp_path / f"visit{day}").mkdir()
        (tmp_path / f"visit{day}" / "traits.json").write_text(json.dumps(traits))
    exe = str(Path(sys.executable).with_name("tomato-nerf"))
    done = subprocess.run([exe, "growth", *(str(tmp_path / f"visit{d}") for d in range(3)), "--days", "0", "7", "14",
                           "--output-dir", str(tmp_path / "growth")], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    data = json.loads((tmp_path / "growth" / "growth.json").read_text())
    assert [i["days"] for i in data["intervals"]] == [7.0, 7.0]
    assert all(len(track) == 3 for track in data["fruit_tracks"])
    assert any(all(k is not None for k in track) for track in data["fruit_tracks"])  # a fruit seen at all three
    assert (tmp_path / "growth" / "growth.png").stat().st_size > 10_000
    relative = json.loads((tmp_path / "visit0" / "traits.json").read_text())
    relative["units"]["metric"] = False
    (tmp_path / "visit0" / "traits.json").write_text(json.dumps(relative))
    done = subprocess.run([exe, "growth", str(tmp_path / "visit0"), str(tmp_path / "visit1"), "--output-dir",
                           str(tmp_path / "again")], capture_output=True, text=True)
    assert done.returncode == 2 and "relative units" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "again").exists()
