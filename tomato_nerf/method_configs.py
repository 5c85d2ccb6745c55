"""Every method this plugin registers with nerfstudio, side by side so the presets' trade is visible."""

from __future__ import annotations

import torch

from nerfstudio.configs.base_config import MachineConfig, ViewerConfig
from nerfstudio.data.datamanagers.base_datamanager import VanillaDataManagerConfig
from nerfstudio.data.dataparsers.nerfstudio_dataparser import NerfstudioDataParserConfig
from nerfstudio.data.pixel_samplers import PixelSamplerConfig
from nerfstudio.engine.optimizers import AdamOptimizerConfig
from nerfstudio.engine.schedulers import ExponentialDecaySchedulerConfig
from nerfstudio.pipelines.base_pipeline import VanillaPipelineConfig
from nerfstudio.plugins.types import MethodSpecification

from tomato_nerf.data.multiscale_datamanager import TomatoDataManagerConfig
from tomato_nerf.models.tiny_nerf import TinyNeRFModelConfig
from tomato_nerf.models.tomato_nerf import TomatoNeRFModelConfig
from tomato_nerf.pipelines.tomato_pipeline import TomatoPipelineConfig
from tomato_nerf.trainer import TomatoTrainerConfig


def _machine() -> MachineConfig:
    """CPU first: nerfstudio defaults to CUDA, which fails outright on a machine without a GPU."""
    return MachineConfig(device_type="cuda" if torch.cuda.is_available() else "cpu")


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
        machine=_machine(),
    )


tiny_nerf_method = MethodSpecification(
    config=_tiny_nerf_trainer(),
    description="tiny-nerf: positional encoding + one MLP, no view directions (citrus mini-NeRF study).",
)


def _tomato_nerf_trainer(
    method_name: str, model: TomatoNeRFModelConfig, rays_per_batch: int, max_iterations: int
) -> TomatoTrainerConfig:
    """The presets share everything but the model's size, rays per batch and iterations."""

    def adam(lr: float) -> dict:
        return {
            "optimizer": AdamOptimizerConfig(lr=lr, eps=1e-15),
            "scheduler": ExponentialDecaySchedulerConfig(lr_final=lr * 0.01, max_steps=max_iterations),
        }

    return TomatoTrainerConfig(
        method_name=method_name,
        steps_per_eval_batch=250,
        steps_per_eval_image=1000,
        steps_per_eval_all_images=1_000_000,
        steps_per_save=500,
        max_num_iterations=max_iterations,
        mixed_precision=False,
        pipeline=TomatoPipelineConfig(
            datamanager=TomatoDataManagerConfig(
                dataparser=NerfstudioDataParserConfig(),
                train_num_rays_per_batch=rays_per_batch,
                eval_num_rays_per_batch=rays_per_batch,
            ),
            model=model,
        ),
        optimizers={"proposal_networks": adam(1e-2), "fields": adam(1e-2)},
        viewer=ViewerConfig(num_rays_per_chunk=1 << 14),
        vis="viewer",
        machine=_machine(),
    )


# The three presets side by side: only the values that trade speed for accuracy differ.
tomato_nerf_fast_method = MethodSpecification(
    config=_tomato_nerf_trainer(
        "tomato-nerf-fast",
        TomatoNeRFModelConfig(
            num_levels=8,
            log2_hashmap_size=18,
            hidden_dim=32,
            hidden_dim_color=32,
            num_proposal_samples_per_ray=(48,),
            num_nerf_samples_per_ray=16,
            proposal_net_args_list=[{"num_levels": 5, "max_res": 96, "log2_hashmap_size": 20, "hidden_dim": 16}],
            eval_num_rays_per_chunk=1 << 14,
        ),
        rays_per_batch=4096,
        max_iterations=3000,
    ),
    description="Tomato-NeRF, CPU preset: small hash grid, 1 proposal net, 16 samples/ray (minutes on a laptop CPU).",
)

tomato_nerf_method = MethodSpecification(
    config=_tomato_nerf_trainer(
        "tomato-nerf",
        TomatoNeRFModelConfig(
            num_levels=12,
            log2_hashmap_size=17,
            num_proposal_samples_per_ray=(64, 32),
            num_nerf_samples_per_ray=24,
            eval_num_rays_per_chunk=1 << 14,
        ),
        rays_per_batch=4096,
        max_iterations=10000,
    ),
    description="Tomato-NeRF (paper): hash grid, proposal sampler, RGB + silhouette + density + smoothness losses, multiscale.",
)

tomato_nerf_big_method = MethodSpecification(
    config=_tomato_nerf_trainer(
        "tomato-nerf-big",
        TomatoNeRFModelConfig(
            num_levels=16,
            log2_hashmap_size=19,
            max_res_cap=4096,
            num_proposal_samples_per_ray=(256, 96),
            num_nerf_samples_per_ray=48,
            eval_num_rays_per_chunk=1 << 15,
        ),
        rays_per_batch=8192,
        max_iterations=30000,
    ),
    description="Tomato-NeRF, GPU-quality preset: 16-level 2^19 hash grid, 2 proposal nets, 48 samples/ray.",
)
