"""LPIPS through torchmetrics' own class with the installed AlexNet weights; PSNR / SSIM alongside.

None of these tests skips when the weights are missing or wrong: they fail, saying "run make install"
(``make test`` installs them first).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.metrics.conftest import files_under
from tests.metrics.lpips_helpers import reference_pair, smooth_images
from tomato_nerf.metrics import fetch_weights
from tomato_nerf.metrics.image_quality import image_metrics, lpips_metric

# LPIPS of reference_pair() (per image), computed by the hand-written OfflineLPIPS this code replaced
# (commit 291a31e, which the old tests matched against torchmetrics within 1e-5), with its own fetched weights:
#   git worktree add /tmp/old 291a31e && cp tests/metrics/lpips_helpers.py /tmp/old/tests/metrics/ && cd /tmp/old \
#   && .venv/bin/python -m tomato_nerf.metrics.fetch_weights && .venv/bin/python -c "from tests.metrics.lpips_helpers \
#   import reference_pair; from tomato_nerf.metrics.lpips import get_lpips; p, t = reference_pair(); \
#   print(['%.9g' % v for v in get_lpips()(p, t, reduction='none')])"
#   -> ['0.392425537', '0.00389565737']
PREVIOUS_IMPLEMENTATION_LPIPS = (0.392425537, 0.00389565737)


def test_installed_weights_pass_the_checksum():
    """Catches a missing, truncated or wrong AlexNet file in the project's cache folder (LPIPS would crash or be
    silently wrong); the failure names the fix."""
    path = fetch_weights.alexnet_weights_file()
    try:
        fetch_weights.verify_weights_file(path)
    except fetch_weights.FetchError as exc:
        pytest.fail(f"LPIPS weights not installed correctly: {exc}")  # the message says "make install"


def _lpips(pred: torch.Tensor, target: torch.Tensor) -> float:
    try:
        return image_metrics(pred, target)["lpips"]
    except FileNotFoundError as exc:
        pytest.fail(str(exc))  # says "run `make install`"


def test_matches_the_previous_implementation():
    """Catches a wrong backbone conversion (kernel axes, conv order, wrong file), a wrong input scaling
    (``normalize``) or missing heads: the values must be those of the independent old implementation."""
    pred, target = reference_pair()
    for i, expected in enumerate(PREVIOUS_IMPLEMENTATION_LPIPS):
        assert _lpips(pred[i : i + 1], target[i : i + 1]) == pytest.approx(expected, abs=1e-6)
    assert _lpips(pred, target) == pytest.approx(np.mean(PREVIOUS_IMPLEMENTATION_LPIPS), abs=1e-6)


def test_identical_images_score_zero_and_different_ones_positive():
    """Catches an LPIPS that is not a distance (e.g. comparing an image with a stale or wrong input)."""
    x = smooth_images(3, 64, 80, seed=3)
    assert _lpips(x, x.clone()) == 0.0
    y = smooth_images(3, 64, 80, seed=4)
    assert _lpips(x, y) > 0.05
    assert _lpips(x, y) == pytest.approx(_lpips(y, x), rel=1e-5)


def test_grows_with_noise():
    """Catches random or constant backbone weights: real AlexNet features rank mild noise below strong noise."""
    x = smooth_images(2, 128, 128, seed=6)
    gen = torch.Generator().manual_seed(7)
    scores = [_lpips(x, (x + s * torch.randn(x.shape, generator=gen)).clamp(0, 1)) for s in (0.01, 0.05, 0.2)]
    assert scores[0] < scores[1] < scores[2]
    assert scores[0] < 0.05
    assert _lpips(x, smooth_images(2, 128, 128, seed=8)) > 5 * scores[0]


def test_nerfacto_builds_the_same_lpips_offline(monkeypatch, tmp_path):
    """Catches weights stored where torchvision does not look once the benchmarks set the peer up (nerfacto's
    ``populate_modules`` would try to download them and crash offline; the autouse fixture turns a download into a
    failure), and a redirect that reaches beyond: with torch's shared cache empty, the same LPIPS built before
    ``configure_peer`` (and after one of our own LPIPS builds) goes to torch's cache, not to ours."""
    import copy

    from nerfstudio.configs.method_configs import all_methods
    from torchmetrics.image.lpip import LearnedPerceptualImagePatchSimilarity

    from benchmarks.peers import configure_peer

    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "shared-torch"))  # torch's cache, empty; ours stays the real one
    pred, target = reference_pair()
    ours = _lpips(pred, target)  # fails first, saying "run make install", when the weights are missing
    assert torch.hub.get_dir() == str(tmp_path / "shared-torch" / "hub")  # lpips_metric put torch hub back
    with pytest.raises(AssertionError, match="tried to download"):
        LearnedPerceptualImagePatchSimilarity(normalize=True)
    configure_peer(copy.deepcopy(all_methods["nerfacto"]))  # what every benchmark run of the peer does first
    nerfacto_lpips = LearnedPerceptualImagePatchSimilarity(normalize=True)  # as nerfacto.py builds it
    assert float(nerfacto_lpips(pred, target)) == pytest.approx(ours, abs=1e-7)
    assert files_under(tmp_path / "shared-torch") == []  # torch hub made the folder for its refused download only


def test_metric_is_built_once_and_keeps_no_scores():
    """Catches a metric rebuilt per image (slow evaluation) or one that keeps every batch's scores (memory
    growing over an ``ns-eval``)."""
    x, y = smooth_images(1, 64, 64, seed=15), smooth_images(1, 64, 64, seed=16)
    first = _lpips(x, y)
    metric = lpips_metric()
    assert lpips_metric() is metric
    assert _lpips(x, y) == first
    assert metric.all_scores == []


def test_missing_weights_fail_with_the_fix(isolated_home):
    """Catches a silent fallback (a download attempt, or LPIPS quietly left out) when the weights are missing,
    and a look in torch's shared cache instead of ours: a valid-looking file there is not used."""
    isolated_home.shared_weights.parent.mkdir(parents=True)
    isolated_home.shared_weights.write_bytes(b"not ours")
    pred, gt = smooth_images(1, 48, 48, seed=9), smooth_images(1, 48, 48, seed=10)
    with pytest.raises(FileNotFoundError, match="make install") as raised:
        image_metrics(pred, gt)
    assert str(isolated_home.weights) in str(raised.value)
    assert not isolated_home.weights.exists()


def test_corrupt_weights_fail_with_the_fix(isolated_home):
    """Catches a torch traceback (or a half-built metric) from a truncated file: one error naming the file and
    ``make install``, which rebuilds it."""
    isolated_home.weights.parent.mkdir(parents=True)
    isolated_home.weights.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(RuntimeError, match="make install") as raised:
        lpips_metric()
    assert str(isolated_home.weights) in str(raised.value)
    assert torch.hub.get_dir() == str(isolated_home.torch_home / "hub")  # put back on failure too


def test_small_images_leave_out_lpips_and_ssim():
    """Catches a fake score (0 or NaN) for images too small for AlexNet (< 32 px) or SSIM's window (< 11 px)."""
    x, y = smooth_images(1, 31, 40, seed=22), smooth_images(1, 31, 40, seed=23)
    assert set(image_metrics(x, y)) == {"psnr", "ssim"}
    assert set(image_metrics(x[..., :10, :], y[..., :10, :])) == {"psnr"}
    assert "lpips" in image_metrics(smooth_images(1, 32, 32, seed=24), smooth_images(1, 32, 32, seed=25))


def test_image_metrics_values():
    """Catches a wrong data range or PSNR formula: PSNR = 10 log10(1 / MSE), SSIM(x, x) = 1, capped PSNR."""
    from torchmetrics.image import PeakSignalNoiseRatio

    gt = smooth_images(1, 64, 64, seed=18)
    pred = (gt + 0.05 * torch.randn(gt.shape, generator=torch.Generator().manual_seed(19))).clamp(0, 1)
    metrics = image_metrics(pred, gt)
    mse = float(((pred - gt) ** 2).mean())
    assert metrics["psnr"] == pytest.approx(10 * np.log10(1.0 / mse), rel=1e-5)
    assert metrics["psnr"] == pytest.approx(float(PeakSignalNoiseRatio(data_range=1.0)(pred, gt)), rel=1e-6)
    assert 0.0 < metrics["ssim"] < 1.0 and 0.0 < metrics["lpips"] < 1.0
    same = image_metrics(gt, gt)
    assert same["ssim"] == pytest.approx(1.0, abs=1e-6) and same["psnr"] == 100.0


def test_rejects_bad_shapes():
    """Catches silently broadcasting a [B, H, W, 3] or mismatched pair into a meaningless score."""
    with pytest.raises(ValueError, match="B, 3, H, W"):
        image_metrics(torch.zeros(1, 32, 32, 3), torch.zeros(1, 32, 32, 3))
    with pytest.raises(ValueError, match="B, 3, H, W"):
        image_metrics(torch.zeros(1, 3, 32, 32), torch.zeros(1, 3, 32, 40))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_follows_image_device():
    """Catches a metric left on the CPU while the images are on the GPU (device mismatch at evaluation)."""
    x, y = smooth_images(1, 64, 64, seed=20), smooth_images(1, 64, 64, seed=21)
    cpu = _lpips(x, y)
    assert _lpips(x.cuda(), y.cuda()) == pytest.approx(cpu, abs=1e-5)
    assert next(lpips_metric().parameters()).device.type == "cuda"


def test_package_exports_are_the_functions():
    """Catches ``from tomato_nerf.metrics import image_metrics`` giving the submodule instead of the function."""
    import tomato_nerf.metrics as metrics
    import tomato_nerf.metrics.image_quality  # noqa: F401  (submodule imported first on purpose)

    assert metrics.image_metrics is image_metrics and callable(metrics.image_metrics)
    assert metrics.lpips_metric is lpips_metric
