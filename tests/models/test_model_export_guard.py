"""ns-export pointcloud on a model whose plant box holds (almost) nothing stops with one line instead of spinning
(nerfstudio 1.1.5's loop draws rays until num_points pass its opacity filter), and a normal export is unchanged."""

from __future__ import annotations

import copy
import shutil
import subprocess
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from tomato_nerf.errors import INPUT_ERROR_EXIT_CODE, InputError
from tomato_nerf.models import export_guard
from tomato_nerf.models.export_guard import MIN_ACCEPTED_FRACTION, MIN_RAYS, too_few_points

RAYS_PER_BATCH = 4096
SPIN_LIMIT = 40
"""Batches after which a test calls the export spinning (the old loop never stopped on an empty box)."""


class StillCollecting(AssertionError):
    pass


def _exporting_pipeline(scene: Path, sigma_log: float):
    """tomato-nerf-fast loaded as ns-export loads it (test mode: rays through the plant box, no images), its plant
    field's density set to exp(sigma_log) everywhere in the box: -30 = a model that learnt nothing there; 0 = a fog
    that 9 % of the export rays cross to opacity 0.5 (what the suite's 32 px plant gives after 120 steps)."""
    from nerfstudio.configs.method_configs import all_methods

    from tomato_nerf.data.multiscale_datamanager import store_scene_model

    config = copy.deepcopy(all_methods["tomato-nerf-fast"])
    config.machine.device_type = "cpu"
    config.pipeline.datamanager.data = scene
    store_scene_model(config.pipeline.datamanager)  # as ns-train stores it in config.yml for ns-export
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pipeline = config.pipeline.setup(device="cpu", test_mode="test")
    pipeline.eval()
    last = pipeline.model.field.density_mlp.layers[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()
        last.bias[0] = sigma_log
    pipeline.datamanager.train_pixel_sampler.num_rays_per_batch = RAYS_PER_BATCH  # as ExportPointCloud.main does
    return pipeline


def _count_batches(pipeline) -> dict:
    """Counts the exporter's ray batches; past SPIN_LIMIT it raises instead of letting the loop spin."""
    count = {"batches": 0}
    draw = pipeline.datamanager.next_train

    def counted(step):
        count["batches"] += 1
        if count["batches"] > SPIN_LIMIT:
            raise StillCollecting(f"still collecting points after {SPIN_LIMIT} batches of {RAYS_PER_BATCH} rays")
        return draw(step)

    pipeline.datamanager.next_train = counted
    return count


def _generate(pipeline, num_points: int):
    from nerfstudio.exporter.exporter_utils import generate_point_cloud

    return generate_point_cloud(pipeline, num_points=num_points, remove_outliers=False, normal_output_name=None)


def test_the_rule_refuses_only_a_nearly_empty_box_and_only_after_enough_rays():
    assert not too_few_points(0, 5000, MIN_RAYS - 1)  # too early to judge
    assert too_few_points(0, 5000, MIN_RAYS)
    assert too_few_points(int(0.005 * 10 * MIN_RAYS), 200_000, 10 * MIN_RAYS)  # 0.5 %: refused
    assert not too_few_points(int(0.02 * 10 * MIN_RAYS), 200_000, 10 * MIN_RAYS)  # 2 %: goes on
    assert not too_few_points(300, 300, MIN_RAYS)  # got its points: the loop ends by itself
    # bounded: a model the rule lets through has its points within 100 x num_points rays
    asked = 200_000
    rays = int(asked / MIN_ACCEPTED_FRACTION)
    assert not too_few_points(int(MIN_ACCEPTED_FRACTION * rays), asked, rays)
    assert too_few_points(int(MIN_ACCEPTED_FRACTION * rays) - 1, asked, rays)


def test_the_guard_leaves_every_other_caller_alone():
    export_guard.check_point_cloud_export(torch.zeros(MIN_RAYS * 4))  # not called by the exporter's loop: nothing


def test_export_of_an_empty_plant_box_stops_with_one_message_after_min_rays(tiny_plant_scene):
    """Before the guard: StillCollecting (the loop drew batch after batch of rays with no point)."""
    pipeline = _exporting_pipeline(tiny_plant_scene, sigma_log=-30.0)
    count = _count_batches(pipeline)
    torch.manual_seed(0)
    with pytest.raises(InputError) as raised:
        _generate(pipeline, num_points=5000)
    message = str(raised.value)
    assert message.startswith(f"the model holds too few plant points: 0 of the 5000 asked after {MIN_RAYS} rays")
    assert "plant box is nearly empty" in message and "mask" in message and "\n" not in message
    assert count["batches"] == MIN_RAYS // RAYS_PER_BATCH


def test_a_normal_export_yields_the_points_asked_and_the_same_cloud_as_without_the_guard(tiny_plant_scene, monkeypatch):
    """A box 9 % of whose rays give a point: the guard judges every batch and lets it go on; the export collects
    what it asked, batch for batch and point for point what nerfstudio's loop gives with the guard switched off."""
    import tomato_nerf.models.tomato_nerf as model_module

    min_rays = RAYS_PER_BATCH  # the guard judges from the first batch on (fewer rays to render than MIN_RAYS)
    monkeypatch.setattr(export_guard, "MIN_RAYS", min_rays)
    num_points = 600  # ~6.7k rays at 9 %: two batches, the guard judging both
    verdicts = []
    rule = export_guard.too_few_points
    monkeypatch.setattr(export_guard, "too_few_points", lambda *args: verdicts.append(rule(*args)) or verdicts[-1])
    pipeline = _exporting_pipeline(tiny_plant_scene, sigma_log=0.0)
    count = _count_batches(pipeline)
    clouds = []
    for guarded in (True, False):
        if not guarded:
            monkeypatch.setattr(model_module, "check_point_cloud_export", lambda alpha: None)
        count["batches"] = 0
        torch.manual_seed(0)
        clouds.append((np.asarray(_generate(pipeline, num_points).points), count["batches"]))
    (points, batches), (old_points, old_batches) = clouds
    assert len(points) >= num_points and batches == old_batches and batches * RAYS_PER_BATCH > min_rays
    assert len(verdicts) == batches and not any(verdicts)  # judged on every batch of the guarded export, let through
    np.testing.assert_array_equal(points, old_points)


def _speck_masks(scene: Path, out: Path) -> Path:
    """The scene with every mask all background but a 2 x 2 px speck (masks that missed the plant)."""
    from PIL import Image

    shutil.copytree(scene, out)
    for path in sorted((out / "masks").glob("*.png")):
        mask = np.zeros_like(np.asarray(Image.open(path)))
        mask[15:17, 15:17] = 255
        Image.fromarray(mask).save(path)
    return out


@pytest.mark.slow
def test_ns_export_on_a_run_trained_on_wrong_masks_exits_2_with_one_line(tiny_plant_scene, tmp_path):
    """The reported case end to end: a real run whose plant box holds nothing (masks all background but a speck,
    10 steps), then `ns-export pointcloud` as a user runs it. Before the guard it was still collecting points after
    4 minutes (the subprocess timeout below); now one `error:` line, exit 2, no traceback."""
    from tests.conftest import ns_command
    from tests.models.model_training import ns_train

    scene = _speck_masks(tiny_plant_scene, tmp_path / "speck")
    config = ns_train(
        "tomato-nerf-fast", scene, tmp_path / "runs", 10, "--pipeline.datamanager.train-num-rays-per-batch", "512",
        "--pipeline.model.background-model", "direction",
    )
    start = time.monotonic()
    result = subprocess.run(
        [ns_command("ns-export"), "pointcloud", "--load-config", str(config), "--output-dir", str(tmp_path / "export"),
         "--num-points", "5000"],
        capture_output=True, text=True, timeout=240,
    )
    elapsed = time.monotonic() - start
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert result.returncode == INPUT_ERROR_EXIT_CODE, result.stderr[-3000:]
    assert len(errors) == 1 and errors[0].startswith("error: the model holds too few plant points: 0 of the 5000 asked")
    assert "Traceback" not in result.stderr + result.stdout
    assert not (tmp_path / "export" / "point_cloud.ply").exists()
    assert elapsed < 200, elapsed
