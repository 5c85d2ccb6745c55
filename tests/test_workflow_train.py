"""workflow.train's step callback: what the benchmarks record their training curve through."""

from __future__ import annotations

import torch


def test_step_callback_sees_every_step_with_its_outputs_and_the_writers_are_closed_after(tiny_plant_scene, tmp_path):
    """Catches a callback that is not called after every step (or called before the step's outputs exist), a
    trainer whose ``last_step`` is another step's, and nerfstudio's event writers left open for the next run."""
    from tomato_nerf import workflow  # first: nerfstudio's writer module alone is a circular import

    from nerfstudio.utils import writer  # noqa: I001

    config = workflow.method_trainer_config("tiny-nerf", tiny_plant_scene, tmp_path / "runs", max_iterations=3, rays_per_batch=64)
    config.pipeline.model.num_layers, config.pipeline.model.layer_width = 2, 16
    seen = []

    def record(step: int, trainer) -> None:
        assert trainer.step == step and trainer.train_started_at > 0
        seen.append((step, float(trainer.last_step.loss), set(trainer.last_step.loss_dict), "psnr" in trainer.last_step.metrics_dict))

    result = workflow.train(config, step_callback=record)
    assert [s[0] for s in seen] == [0, 1, 2] and result.steps == 3
    assert all(torch.isfinite(torch.tensor(loss)) and terms == {"rgb_loss"} and psnr for _, loss, terms, psnr in seen), seen
    assert 0 < result.setup_seconds < result.seconds and 0 < result.train_seconds < result.seconds
    assert result.config_path.exists() and not writer.EVENT_WRITERS
