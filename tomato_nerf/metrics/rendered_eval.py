"""Plant / background / full-image scores for a model whose own evaluation scores whole images only (nerfacto).

Each test view is rendered once (``model.get_outputs_for_camera``) and scored with the function our models'
evaluation uses (:func:`~tomato_nerf.metrics.image_quality.view_metrics`),
so a peer's ``psnr`` / ``psnr_plant`` / ``psnr_background`` rows compare with ours number for number.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Dict, List

import torch

from tomato_nerf.metrics.image_quality import view_metrics
from tomato_nerf.progress import progress_bar


@torch.no_grad()
def rendered_image_metrics(pipeline) -> Dict[str, float]:
    """Mean over the eval split of the whole-image metrics and, on views with a plant mask, the region metrics."""
    dataset = pipeline.datamanager.eval_dataset
    model = pipeline.model
    cameras = dataset.cameras.to(model.device)
    values: Dict[str, List[float]] = defaultdict(list)
    was_training = model.training
    model.eval()
    try:
        with progress_bar() as progress:
            task = progress.add_task("rendering the test views", total=len(dataset))
            for index in range(len(dataset)):
                data = dataset[index]
                rgb = model.get_outputs_for_camera(cameras[index : index + 1])["rgb"]
                scores = view_metrics(rgb, data["image"][..., :3].to(rgb.device), data.get("mask"))
                for name, value in scores.items():
                    values[name].append(value)
                progress.advance(task)
    finally:
        model.train(was_training)
    return {name: float(sum(scores) / len(scores)) for name, scores in values.items()}
