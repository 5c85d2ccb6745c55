"""Fixtures for the offline LPIPS tests: no network, fresh lazy state, weights (random or fetched)."""

from __future__ import annotations

import pytest
import torch
import torchvision

from tests.metrics.lpips_helpers import random_state_dict
from tomato_nerf.metrics import lpips_weights
from tomato_nerf.metrics.lpips import reset_lpips

NOT_FETCHED = (
    "LPIPS AlexNet weights not fetched (no valid {path}); run `python -m tomato_nerf.metrics.fetch_weights` "
    "(make install does)"
)


def _refuse_download(*args, **kwargs):
    raise AssertionError(f"a test tried to download weights: {args[:1]}")


@pytest.fixture(autouse=True)
def no_downloads_and_fresh_lpips(monkeypatch):
    """Any weight download fails the test; the shared LPIPS instance starts and ends unbuilt."""
    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", _refuse_download)
    monkeypatch.setattr(torchvision.models._api, "load_state_dict_from_url", _refuse_download)
    reset_lpips()
    yield
    reset_lpips()


@pytest.fixture(scope="session")
def fetched_state_dict() -> dict:
    """The state dict written by fetch_weights (skips when absent)."""
    state = lpips_weights.load_cache_file()
    if state is None:
        pytest.skip(NOT_FETCHED.format(path=lpips_weights.cache_file()))
    return state


@pytest.fixture(params=["random", "fetched"])
def state_dict(request) -> dict:
    """Both a random-weights network (always) and the real one (when fetched)."""
    if request.param == "random":
        return random_state_dict()
    return request.getfixturevalue("fetched_state_dict")
