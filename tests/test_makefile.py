"""`make test`'s exit status: pytest's own, "no tests collected" (exit 5) included (CI counts a run that tested
nothing as a failure; a -k filter or path matching nothing is a mistake in PYTEST_ARGS)."""

from __future__ import annotations

import os
import shutil
import subprocess

import pytest

from tests.conftest import REPO


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
@pytest.mark.parametrize("pytest_rc, make_fails", [(0, False), (1, True), (5, True)])
def test_make_test_passes_pytests_exit_status_on(tmp_path, pytest_rc, make_fails):
    """A stand-in python (exit ``pytest_rc``) in a stand-in venv; ``-o install`` skips the set-up. Catches a
    recipe that turns exit 5 (or any failure) into success, or fails a passing run."""
    fake = tmp_path / "venv" / "bin" / "python"
    fake.parent.mkdir(parents=True)
    fake.write_text(f'#!/bin/sh\necho "$@"\nexit {pytest_rc}\n')
    fake.chmod(0o755)
    proc = subprocess.run(["make", "-s", "-o", "install", "test", f"VENV={tmp_path / 'venv'}",
                           "PYTEST_ARGS=-k matches_nothing"], cwd=REPO, capture_output=True, text=True,
                          timeout=60, env=dict(os.environ, MAKEFLAGS=""))
    assert "-m pytest -q -k matches_nothing" in proc.stdout, proc.stdout + proc.stderr
    assert (proc.returncode != 0) == make_fails, proc.stdout + proc.stderr
    assert ("collected no tests" in proc.stderr) == (pytest_rc == 5), proc.stderr
