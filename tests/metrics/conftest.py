"""Fixtures for the LPIPS tests: no download may happen, the shared metric starts and ends unbuilt."""

from __future__ import annotations

import pytest
import torch

from tomato_nerf.metrics.image_quality import lpips_metric


def _refuse_download(url, *args, **kwargs):
    raise AssertionError(f"a test tried to download {url}")


@pytest.fixture(autouse=True)
def no_downloads_and_fresh_lpips(monkeypatch):
    """torch hub's downloader fails the test (torchvision calls it only when the cache file is absent)."""
    monkeypatch.setattr(torch.hub, "download_url_to_file", _refuse_download)
    lpips_metric.cache_clear()
    yield
    lpips_metric.cache_clear()


@pytest.fixture
def empty_torch_home(monkeypatch, tmp_path):
    """``$TORCH_HOME`` pointed at an empty folder; returns the hub checkpoint file torchvision would read."""
    from tomato_nerf.metrics.fetch_weights import alexnet_weights_file

    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    path = alexnet_weights_file()
    assert str(path).startswith(str(tmp_path))
    return path
