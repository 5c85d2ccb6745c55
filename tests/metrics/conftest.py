"""Fixtures for the LPIPS tests: no download may happen, the shared metric starts and ends unbuilt, torch hub's
dir is put back after each test, and ``isolated_home`` gives a test a home of its own."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from tomato_nerf.metrics.image_quality import lpips_metric


def _refuse_download(url, *args, **kwargs):
    raise AssertionError(f"a test tried to download {url}")


@pytest.fixture(autouse=True)
def no_downloads_and_fresh_lpips(monkeypatch):
    """torch hub's downloader fails the test (torchvision calls it only when the cache file is absent)."""
    monkeypatch.setattr(torch.hub, "download_url_to_file", _refuse_download)
    monkeypatch.setattr(torch.hub, "_hub_dir", getattr(torch.hub, "_hub_dir", None))  # restored after the test
    lpips_metric.cache_clear()
    yield
    lpips_metric.cache_clear()


def files_under(folder: Path) -> list:
    """Every file (or link) below ``folder``, relative to it; [] when it does not exist."""
    return sorted(str(p.relative_to(folder)) for p in Path(folder).rglob("*") if p.is_file() or p.is_symlink())


@pytest.fixture
def isolated_home(monkeypatch, tmp_path):
    """``$HOME`` and ``$TORCH_HOME`` pointed at empty folders, no ``$TOMATO_NERF_CACHE`` / ``$XDG_CACHE_HOME``,
    torch hub's dir unset (so it follows ``$TORCH_HOME``). Attributes: ``home``; ``weights``, where our AlexNet
    must go (``~/.cache/tomato-nerf/torch/hub/checkpoints/...``); ``torch_home`` and ``shared_weights``, torch's
    shared cache and the file torchvision would read there; ``xdg_torch``, torch's default cache under ``$HOME``."""
    from tomato_nerf.metrics import fetch_weights

    home, torch_home = tmp_path / "home", tmp_path / "torch-home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("TORCH_HOME", str(torch_home))
    monkeypatch.delenv(fetch_weights.CACHE_ENV, raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setattr(torch.hub, "_hub_dir", None)
    name = "alexnet-owt-7be5be79.pth"
    paths = SimpleNamespace(
        home=home,
        weights=home / ".cache" / "tomato-nerf" / "torch" / "hub" / "checkpoints" / name,
        torch_home=torch_home,
        shared_weights=torch_home / "hub" / "checkpoints" / name,
        xdg_torch=home / ".cache" / "torch",
    )
    assert fetch_weights.alexnet_weights_file() == paths.weights
    assert fetch_weights.shared_weights_file() == paths.shared_weights
    return paths


@pytest.fixture
def empty_cache(isolated_home):
    """The path our AlexNet file must have in ``isolated_home`` (nothing is there yet)."""
    return isolated_home.weights
