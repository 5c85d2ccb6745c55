"""`tomato-nerf synth`: flags, bad input as InputError, atomic output, replacing an earlier scene."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import tyro

from tomato_nerf.errors import InputError
from tomato_nerf.synth import make_scene
from tomato_nerf.synth.command import Synth

TINY = dict(views=2, res=8, gt_points=500, supersample=1)


def test_cli_flags_reach_the_scene(tmp_path: Path, capsys):
    cmd = tyro.cli(Synth, args=[str(tmp_path / "s"), "--kind", "cherry", "--views", "3", "--res", "12", "--seed", "4", "--gt-points", "800"])
    info = cmd.main()
    assert (info.kind, info.views, info.res, info.seed) == ("cherry", 3, 12, 4)
    meta = json.loads((tmp_path / "s" / "scene.json").read_text())
    assert meta["kind"] == "cherry" and meta["views"] == 3 and meta["gt_points"]["count"] == 800
    out = capsys.readouterr().out
    assert "cherry" in out and f"{info.fruit_count} fruit" in out and str(tmp_path / "s") in out


@pytest.mark.parametrize(
    "overrides, words",
    [
        (dict(views=1), "--views"),
        (dict(res=4), "--res"),
        (dict(supersample=2), "--supersample"),
        (dict(fov_deg=179.0), "--fov"),
        (dict(kind="potato"), "kind"),
        (dict(height_jitter=-0.1), "--height-jitter"),
    ],
)
def test_bad_settings_are_input_errors(tmp_path: Path, overrides, words):
    with pytest.raises(InputError, match=words.replace("-", r"\-")) as error:
        make_scene(tmp_path / "s", **{**TINY, **overrides})
    assert "\n" not in str(error.value)
    assert not (tmp_path / "s").exists()


def test_output_that_is_not_ours_is_refused(tmp_path: Path):
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("keep me")
    with pytest.raises(InputError, match="not an earlier synth scene"):
        make_scene(busy, **TINY)
    assert (busy / "notes.txt").read_text() == "keep me"
    a_file = tmp_path / "file.png"
    a_file.write_bytes(b"x")
    with pytest.raises(InputError, match="not a folder"):
        make_scene(a_file, **TINY)
    with pytest.raises(InputError, match="cannot create"):  # unwritable: the parent is a file
        make_scene(a_file / "scene", **TINY)
    with pytest.raises(InputError):
        Synth(output=busy, views=2, res=8).main()


def test_empty_folder_and_earlier_scene_are_replaced(tmp_path: Path):
    target = tmp_path / "scene"
    target.mkdir()
    first = make_scene(target, seed=0, **TINY)
    second = make_scene(target, seed=1, **TINY)
    assert json.loads(second.scene_json.read_text())["seed"] == 1 and first.path == second.path
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene"]


def test_interrupted_run_leaves_nothing(tmp_path: Path):
    def stop(done, total):
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        make_scene(tmp_path / "s", views=4, res=8, gt_points=500, progress=stop)
    assert list(tmp_path.iterdir()) == []


def test_height_jitter_moves_cameras_within_bounds(tmp_path: Path):
    info = make_scene(tmp_path / "s", views=6, res=8, gt_points=500, supersample=1, height_jitter=0.03)
    frames = json.loads(info.transforms.read_text())["frames"]
    heights = [f["transform_matrix"][2][3] for f in frames]
    offsets = [h - info.camera_height for h in heights]
    assert max(abs(o) for o in offsets) <= 0.03 and len(set(round(o, 9) for o in offsets)) == 6
