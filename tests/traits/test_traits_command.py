"""`tomato-nerf traits` on the true surface of small synthetic plants, scored against traits_truth.json."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tomato_nerf.errors import InputError
from tomato_nerf.point_cloud_io import read_ply, write_ply
from tomato_nerf.traits.command import Traits
from tomato_nerf.traits.frame import rotation_to_z
from tomato_nerf.traits.scoring import score_traits


def _truth(scene: Path) -> dict:
    return json.loads((scene / "traits_truth.json").read_text())


@pytest.mark.parametrize("kind", ["tomato", "cherry"])
def test_traits_of_the_true_surface_match_the_truth(kind, request, tmp_path):
    scene = request.getfixturevalue(f"{kind}_scene")
    data = Traits(source=scene / "gt_points.ply", output_dir=tmp_path / "traits").main()
    truth = _truth(scene)
    score = score_traits(data, truth)
    if kind == "tomato":  # a few big fruit: the count is right within one, nothing found that is not a fruit
        assert abs(score["found_count"] - score["true_count"]) <= 1 and score["precision"] == 1.0
    else:  # many small ones, some touching
        assert score["precision"] >= 0.95 and score["recall"] >= 0.85
    # m vs mm, or a diameter read on the wrong axis, is far outside these
    assert score["median_equatorial_diameter_error"] <= 0.02 and score["max_equatorial_diameter_error"] <= 0.1
    assert score["median_polar_diameter_error"] <= 0.02
    assert score["height_error"] <= 0.005
    assert score["stage_agreement"] >= 0.8
    true_trusses = {truth["fruit"][i]["truss"] for i, _ in score["pairs"]}
    assert abs(data["truss_count"] - len(true_trusses)) <= 1

    assert data["units"]["metric"] and data["units"]["metric_scale"]["source"] == "synthetic"
    with open(tmp_path / "traits" / "traits.csv") as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == data["fruit_count"] == len(data["fruit"])
    for row, fruit in zip(rows, data["fruit"]):
        assert float(row["equatorial_diameter_mm"]) == fruit["equatorial_diameter_mm"]
        assert row["usda_stage"] == fruit["usda_stage"]
    for name in ("height", "canopy_width", "convex_hull_volume", "ripeness", "fruit_clusters", "truss"):
        assert data["estimates"][name]
    with Image.open(tmp_path / "traits" / "traits.png") as picture:
        assert picture.width >= 1200 and picture.height >= 600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["traits"]  # nothing left beside it


def _tilted_capture(scene: Path, folder: Path, metres_per_unit: float | None) -> Path:
    """The scene as a capture would give it: another up axis, another unit (``metres_per_unit``, None: unknown)."""
    rotation = rotation_to_z(np.array([0.2, -0.9, 0.4])).T  # plant up (0,0,1) -> (0.2, -0.9, 0.4) normalised
    units = metres_per_unit or 0.004
    cloud = read_ply(scene / "gt_points.ply")
    folder.mkdir()
    write_ply(folder / "cloud.ply", cloud.points @ rotation.T / units, cloud.colors)
    meta = json.loads((scene / "transforms.json").read_text())
    for frame in meta["frames"]:
        c2w = np.asarray(frame["transform_matrix"])
        c2w[:3, :3] = rotation @ c2w[:3, :3]
        c2w[:3, 3] = rotation @ c2w[:3, 3] / units
        frame["transform_matrix"] = c2w.tolist()
    meta["frames"] = meta["frames"] * 3  # a 2-view scene: an orbit needs 3 camera centres at least
    for k, frame in enumerate(meta["frames"]):  # spread them round the orbit axis
        c2w = np.asarray(frame["transform_matrix"])
        turn = rotation @ _about_z(2 * np.pi * k / len(meta["frames"])) @ rotation.T
        c2w[:3, :] = turn @ c2w[:3, :]
        frame["transform_matrix"] = c2w.tolist()
    ground = meta["ground_plane"]  # n . p + d = 0 becomes (R n) . p' + d / units = 0 for p' = R p / units
    meta["ground_plane"] = {"normal": (rotation @ np.asarray(ground["normal"])).tolist(),
                            "offset": ground["offset"] / units}
    if metres_per_unit is None:
        del meta["metric_scale"]
    else:
        meta["metric_scale"] = {"metres_per_unit": metres_per_unit, "uncertainty": 0.001, "source": "aruco"}
    (folder / "transforms.json").write_text(json.dumps(meta))
    return folder / "cloud.ply"


def _about_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def test_up_axis_and_metric_scale_come_from_the_scene(tomato_scene, tmp_path):
    cloud = _tilted_capture(tomato_scene, tmp_path / "capture", metres_per_unit=0.004)
    data = Traits(source=cloud, output_dir=tmp_path / "traits").main()
    truth = _truth(tomato_scene)
    assert data["units"]["metric_scale"] == {"metres_per_unit": 0.004, "uncertainty": 0.001, "source": "aruco"}
    assert abs(data["plant"]["height_m"] - truth["plant_height"]) <= 0.005 * truth["plant_height"]
    found = sorted(f["equatorial_diameter_mm"] / 1000 for f in data["fruit"])
    true = sorted(f["equatorial_diameter"] for f in truth["fruit"])
    assert abs(len(found) - len(true)) <= 1
    if len(found) == len(true):
        np.testing.assert_allclose(found, true, rtol=0.02)
    heights = sorted(f["height_m"] for f in data["fruit"])  # above the pot base, along the true up axis
    assert abs(heights[0] - min(f["centre"][2] for f in truth["fruit"])) < 0.01


def test_without_a_metric_scale_everything_is_in_relative_units(tomato_scene, tmp_path):
    cloud = _tilted_capture(tomato_scene, tmp_path / "capture", metres_per_unit=None)
    data = Traits(source=cloud, output_dir=tmp_path / "traits").main()
    truth = _truth(tomato_scene)
    assert not data["units"]["metric"] and data["units"]["metric_scale"] is None
    assert "relative units" in data["units"]["note"]
    assert set(data["plant"]) == {"height_rel", "canopy_width_rel", "convex_hull_volume_rel3"}
    # the cloud's own unit is 4 mm: the height is 1/0.004 times the metres, and said in no metric unit
    assert abs(data["plant"]["height_rel"] * 0.004 - truth["plant_height"]) <= 0.005 * truth["plant_height"]
    text = (tmp_path / "traits" / "traits.csv").read_text().splitlines()[0] + json.dumps(data["fruit"])
    assert "_mm" not in text and "_m\"" not in text and "cm3" not in text and "equatorial_diameter_rel" in text
    with pytest.raises(InputError, match="relative units"):
        score_traits(data, truth)


def _run_cli(argv, monkeypatch, capsys) -> tuple[int, str]:
    from tomato_nerf.cli import entrypoint

    monkeypatch.setattr(sys, "argv", ["tomato-nerf", "traits", *map(str, argv)])
    with pytest.raises(SystemExit) as exit_info:
        entrypoint()
    return exit_info.value.code, capsys.readouterr().err


def _bad_inputs(scene: Path, folder: Path) -> dict:
    cloud = read_ply(scene / "gt_points.ply")
    folder.mkdir()
    leaf_green = np.tile(np.array([[61, 112, 31]], dtype=np.uint8), (len(cloud.points), 1))
    write_ply(folder / "all_leaf_green.ply", cloud.points, leaf_green)
    write_ply(folder / "few.ply", cloud.points[:500], cloud.colors[:500])
    write_ply(folder / "no_colours.ply", cloud.points)
    (folder / "garbage.ply").write_bytes(b"this is not a point cloud\n")
    (folder / "cloud.txt").write_text("0 0 0\n")
    return {
        "all_leaf_green.ply": "no fruit-coloured points",
        "few.ply": "500 usable points",
        "no_colours.ply": "no colours",
        "garbage.ply": "not a readable PLY",
        "cloud.txt": "unsupported point cloud type",
        "missing.ply": "does not exist",
    }


def test_bad_inputs_are_one_line_and_write_nothing(tomato_scene, tmp_path, monkeypatch, capsys):
    cases = _bad_inputs(tomato_scene, tmp_path / "inputs")
    for name, words in cases.items():
        code, err = _run_cli([tmp_path / "inputs" / name, "--output-dir", tmp_path / "out"], monkeypatch, capsys)
        assert code == 2, name
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and words in lines[0] and name in lines[0], (name, err)
        assert not (tmp_path / "out").exists(), name
        assert not list(tmp_path.glob(".out.partial-*")), name
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("keep me")
    code, err = _run_cli([tomato_scene / "gt_points.ply", "--output-dir", foreign], monkeypatch, capsys)
    assert code == 2 and "does not hold an earlier traits output" in err and (foreign / "notes.txt").exists()
    code, err = _run_cli([tomato_scene / "gt_points.ply", "--cloud-frame", "dataparser", "--output-dir", tmp_path / "o"],
                         monkeypatch, capsys)
    assert code == 2 and "needs the run" in err


def test_a_rerun_replaces_an_earlier_output(tomato_scene, tmp_path):
    target = tmp_path / "traits"
    target.mkdir()
    (target / "traits.json").write_text("{}")  # an earlier output (a killed run leaves none: files are staged)
    (target / "traits.csv").write_text("stale")
    (target / "old_extra.txt").write_text("from the earlier output")
    data = Traits(source=tomato_scene, output_dir=target).main()  # a scene folder: its true surface
    assert data["source"]["kind"] == "scene" and data["source"]["cloud"].endswith("gt_points.ply")
    assert sorted(p.name for p in target.iterdir()) == ["traits.csv", "traits.json", "traits.png"]
    assert json.loads((target / "traits.json").read_text())["fruit_count"] == data["fruit_count"] > 0
