"""staged_dir / staged_file: the target changes only on normal exit, never half-written."""

import os
import stat

import pytest

from tomato_nerf.staging import staged_dir, staged_file


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def test_staged_dir_replaces_existing_target_on_success(tmp_path):
    target = tmp_path / "scene"
    target.mkdir()
    (target / "old.txt").write_text("old")
    with staged_dir(target) as staging:
        assert staging.parent == tmp_path and staging.name.startswith(".scene.partial-")
        assert not target.joinpath("new.txt").exists()
        (staging / "new.txt").write_text("new")
    assert sorted(p.name for p in target.iterdir()) == ["new.txt"]
    assert _leftovers(tmp_path) == []
    assert stat.S_IMODE(target.stat().st_mode) == 0o777 & ~_umask()


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_staged_dir_keeps_target_on_error(tmp_path, error):
    target = tmp_path / "scene"
    target.mkdir()
    (target / "old.txt").write_text("old")
    with pytest.raises(error):
        with staged_dir(target) as staging:
            (staging / "new.txt").write_text("half")
            raise error()
    assert sorted(p.name for p in target.iterdir()) == ["old.txt"]
    assert _leftovers(tmp_path) == []


def test_staged_dir_without_overwrite_refuses_existing(tmp_path):
    target = tmp_path / "scene"
    target.mkdir()
    with pytest.raises(FileExistsError):
        with staged_dir(target, overwrite=False):
            pass
    with staged_dir(tmp_path / "fresh", overwrite=False) as staging:
        (staging / "a").write_text("a")
    assert (tmp_path / "fresh" / "a").read_text() == "a"


def test_staged_file_replaces_on_success_and_keeps_suffix(tmp_path):
    target = tmp_path / "cloud.ply"
    target.write_text("old")
    with staged_file(target) as temporary:
        assert temporary.parent == tmp_path and temporary.name.startswith(".cloud.ply.partial-")
        assert temporary.suffix == ".ply"
        temporary.write_text("new")
        assert target.read_text() == "old"
    assert target.read_text() == "new"
    assert _leftovers(tmp_path) == []
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~_umask()


@pytest.mark.parametrize("error", [ValueError, KeyboardInterrupt])
def test_staged_file_unlinks_on_error(tmp_path, error):
    target = tmp_path / "cloud.ply"
    staging = tmp_path / "stage"
    with pytest.raises(error):
        with staged_file(target, staging_dir=staging) as temporary:
            assert temporary.parent == staging
            temporary.write_text("half")
            raise error()
    assert not target.exists()
    assert list(staging.iterdir()) == []


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask
