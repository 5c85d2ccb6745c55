"""Every method this plugin registers with nerfstudio, side by side so the presets' trade is visible.

Importing this module (nerfstudio does it for every ``ns-*`` command) also makes our checkpoints
loadable under torch's weights-only default (see :mod:`tomato_nerf.checkpoints`).
"""

from __future__ import annotations

from nerfstudio.configs.base_config import ViewerConfig
from nerfstudio.data.datamanagers.base_datamanager import VanillaDataManagerConfig
from nerfstudio.data.dataparsers.nerfstudio_dataparser import NerfstudioDataParserConfig
from nerfstudio.data.pixel_samplers import PixelSamplerConfig
from nerfstudio.engine.optimizers import AdamOptimizerConfig
from nerfstudio.engine.schedulers import ExponentialDecaySchedulerConfig
from nerfstudio.pipelines.base_pipeline import VanillaPipelineConfig
from nerfstudio.plugins.types import MethodSpecification

from tomato_nerf.checkpoints import TomatoTrainerConfig, allow_numpy_in_checkpoints
from tomato_nerf.models.tiny_nerf import TinyNeRFModelConfig

allow_numpy_in_checkpoints()


def _tiny_nerf_trainer() -> TomatoTrainerConfig:
    return TomatoTrainerConfig(
        method_name="tiny-nerf",
        steps_per_eval_batch=100,
        steps_per_eval_image=500,
        steps_per_eval_all_images=1_000_000,
        steps_per_save=250,
        max_num_iterations=2000,
        mixed_precision=False,
        pipeline=VanillaPipelineConfig(
            datamanager=VanillaDataManagerConfig(
                dataparser=NerfstudioDataParserConfig(),
                train_num_rays_per_batch=1024,
                eval_num_rays_per_batch=1024,
                # tiny-nerf has no background model: it fits whole images, so rays come from everywhere.
                pixel_sampler=PixelSamplerConfig(ignore_mask=True),
            ),
            model=TinyNeRFModelConfig(eval_num_rays_per_chunk=4096),
        ),
        optimizers={
            "fields": {
                "optimizer": AdamOptimizerConfig(lr=5e-4, eps=1e-8),
                "scheduler": ExponentialDecaySchedulerConfig(lr_final=5e-5, max_steps=20000),
            }
        },
        viewer=ViewerConfig(num_rays_per_chunk=4096),
        vis="viewer",
    )


tiny_nerf_method = MethodSpecification(
    config=_tiny_nerf_trainer(),
    description="tiny-nerf: positional encoding + one MLP, no view directions (citrus mini-NeRF study).",
)

# Placeholders until the Tomato-NeRF model lands (issue 3); they must exist for nerfstudio's registry.
tomato_nerf_method = tiny_nerf_method
tomato_nerf_fast_method = tiny_nerf_method
tomato_nerf_big_method = tiny_nerf_method
