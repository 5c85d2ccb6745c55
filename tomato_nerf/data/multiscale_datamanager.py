"""Tomato-NeRF's data manager: multiscale, mask-aware ray batches (paper section IV.A).

Training pixels come from an in-memory pool of every training image at every scale s (area filter; masks
by majority vote; :mod:`.pixel_pool`), drawn uniformly over the whole pool -- plant and background alike --
with the cameras rescaled by 1/s (:mod:`.multiscale`), so ``ray_bundle.pixel_area`` is the footprint of the
pixel at its scale (Mip-NeRF's multiscale training). Loss weights s^p (normalised to mean 1; p =
``scale_loss_exponent``, 2 = every scale the same total weight, 0 = every pixel alike).

The scene model (plant box, footprint, masks, SfM depth; :mod:`.scene_model`) is decided once, before the
run folder is written, and stored in this config (``scene_model``, saved in config.yml); this class only
reads it, into both datasets' ``metadata["scene_model"]`` for the model. Outside training (``ns-eval`` /
``ns-export`` / ``ns-viewer``: test and inference modes) no training image is loaded: the training rays the
exporter draws come from the pool's layout alone: full-resolution pixels whose rays cross the plant box.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Literal, Optional, Tuple, Type, Union

import torch
import tyro
from torch import Tensor

from nerfstudio.cameras.rays import RayBundle
from nerfstudio.configs.dataparser_configs import AnnotatedDataParserUnion
from nerfstudio.data.datamanagers.base_datamanager import VanillaDataManager, VanillaDataManagerConfig
from nerfstudio.data.dataparsers.nerfstudio_dataparser import NerfstudioDataParserConfig
from nerfstudio.data.utils.dataloaders import FixedIndicesEvalDataloader, RandIndicesEvalDataloader
from nerfstudio.model_components.ray_generators import RayGenerator
from nerfstudio.utils.math import intersect_aabb
from nerfstudio.utils.rich_utils import CONSOLE

from tomato_nerf.data.multiscale import multiscale_cameras
from tomato_nerf.data.pixel_pool import PixelPool, load_pixel_pool, pixel_layout
from tomato_nerf.data.plant_dataset import PlantDataset
from tomato_nerf.data.scene_model import PlantBoxSource, SceneModel, decide_scene_model, load_sfm_depth_sampler
from tomato_nerf.data.sparse_depth import SparseDepthSampler
from tomato_nerf.errors import InputError, nerfstudio_boundary

_MISSED = 1e10  # intersect_aabb's t for a ray that misses the box


@dataclass
class TomatoDataManagerConfig(VanillaDataManagerConfig):
    """Multiscale pixel pool + the stored scene model on top of nerfstudio's VanillaDataManager."""

    _target: Type = field(default_factory=lambda: TomatoDataManager)
    dataparser: AnnotatedDataParserUnion = field(default_factory=NerfstudioDataParserConfig)
    """Specifies the dataparser used to unpack the data."""
    multiscale: bool = True
    """Train (and evaluate) on the image pyramid at ``scales``; off = full resolution only."""
    scales: Tuple[int, ...] = (1, 2, 4, 8)
    """Downscale factors of the pyramid (Mip-NeRF uses 1, 2, 4, 8)."""
    scale_loss_exponent: float = 2.0
    """A pixel at scale s weighs s^p in the loss (mean 1 over the pool): 2 = Mip-NeRF's area weighting, every scale
    the same total weight; 0 = every pixel alike, full resolution (3/4 of the pixels) dominates; 1 in between."""
    plant_box_source: PlantBoxSource = "auto"
    """Where the plant box comes from: the masks' visual hull, SfM points, none; auto = masks, else SfM, else none."""
    plant_box_margin: float = 0.05
    """Margin added on each side of the plant box, as a fraction of its size along that axis."""
    hull_resolution: int = 64
    """Voxels per axis of the visual-hull grid over the scene box."""
    hull_min_view_fraction: float = 0.5
    """A hull voxel must project into at least this fraction of the training images (see plant_box.carve_hull)."""
    sfm_depth_rays_per_batch: int = 256
    """SfM depth rays in each training batch when frames have sparse_depth_path files (0 = off)."""
    sfm_depth_plant_box_only: bool = True
    """Keep only the SfM observations whose point lies in the plant box (the plant field cannot fit the others)."""
    scene_model: tyro.conf.Suppress[Optional[SceneModel]] = None
    """Decided once per scene before the run folder is written (:func:`store_scene_model`), saved in config.yml."""

    def active_scales(self) -> Tuple[int, ...]:
        """The scales in use: ``scales`` when multiscale, else (1,)."""
        if not self.multiscale:
            return (1,)
        scales = tuple(int(scale) for scale in self.scales)
        if not scales or min(scales) < 1 or len(set(scales)) != len(scales):
            raise InputError(
                f"bad multiscale scales {self.scales}", fix="give distinct integers >= 1, e.g. --scales 1 2 4 8"
            )
        return scales

    def check(self) -> None:
        """The flags' values, checked before anything is read or written (InputError, one line)."""
        self.active_scales()
        if not 0.0 <= self.scale_loss_exponent <= 4.0:  # also refuses nan
            raise InputError(
                f"bad --pipeline.datamanager.scale-loss-exponent {self.scale_loss_exponent}",
                fix="give a number from 0 (every pixel alike) to 2 (Mip-NeRF's area weighting); 4 at most",
            )


def store_scene_model(config: TomatoDataManagerConfig) -> SceneModel:
    """Decide the scene model from the training split (as training will see it) and keep it in ``config``;
    a stored one is kept. ``TomatoTrainerConfig.save_config`` calls this, so config.yml carries it."""
    if config.scene_model is None:
        config.check()
        if config.data is not None:
            config.dataparser.data = config.data
        outputs = config.dataparser.setup().get_dataparser_outputs(split="train")
        dataset = PlantDataset(outputs, scale_factor=config.camera_res_scale_factor)
        config.scene_model = decide_scene_model(config, dataset)
    return config.scene_model


class TomatoDataManager(VanillaDataManager[PlantDataset]):
    """VanillaDataManager whose batches come from a multiscale pixel pool (see the module docstring).

    Attributes beyond nerfstudio's:
        scene_model: the stored :class:`SceneModel` (also in both datasets' ``metadata["scene_model"]``).
        train_pool, eval_pool: the :class:`PixelPool` of each split (colour-less layouts outside training).
        train_sparse_depth: the SfM depth rays of the training images (None without, or outside training).
        train_multiscale_cameras, eval_multiscale_cameras: the cameras at every scale, scale-major
            (index ``k * N + i`` = image i at ``scales[k]``); ``batch["indices"][:, 0]`` indexes them.
    """

    config: TomatoDataManagerConfig
    train_pool: Optional[PixelPool] = None
    eval_pool: Optional[PixelPool] = None
    train_sparse_depth: Optional[SparseDepthSampler] = None

    @nerfstudio_boundary  # ns-eval / ns-export / ns-viewer build it: a bad flag is one line there too
    def __init__(
        self,
        config: TomatoDataManagerConfig,
        device: Union[torch.device, str] = "cpu",
        test_mode: Literal["test", "val", "inference"] = "val",
        world_size: int = 1,
        local_rank: int = 0,
        **kwargs,
    ):
        config.check()
        self.scales = config.active_scales()  # setup_train (called by the base constructor) needs it
        super().__init__(config, device=device, test_mode=test_mode, world_size=world_size, local_rank=local_rank, **kwargs)
        # Not stored: a data manager built directly, not through ns-train (decided here, for this object only).
        self.scene_model = config.scene_model or decide_scene_model(config, self.train_dataset)
        for dataset in (self.train_dataset, self.eval_dataset):
            dataset.metadata["scene_model"] = self.scene_model
        if self.is_training and self.scene_model.has_sfm_depth:
            self.train_sparse_depth = load_sfm_depth_sampler(
                config, self.train_dataset, self._plant_aabb(), device=str(self.device)
            )

    def _plant_aabb(self) -> Optional[Tensor]:
        box = self.scene_model.plant_scene_box()
        return box.aabb if box is not None else None

    @property
    def is_training(self) -> bool:
        """ns-train builds the data manager in "val" mode; ns-eval / ns-export / ns-viewer in test / inference."""
        return self.test_mode == "val"

    def _pool(self, dataset: PlantDataset, split: str) -> PixelPool:
        if self.is_training:
            return load_pixel_pool(dataset, self.scales, self.config.scale_loss_exponent, split)
        heights = [int(h) for h in dataset.cameras.height.view(-1)]
        widths = [int(w) for w in dataset.cameras.width.view(-1)]
        return pixel_layout(heights, widths, self.scales, self.config.scale_loss_exponent)

    def setup_train(self):
        """Builds the training pool, the multiscale cameras and their ray generator."""
        assert self.train_dataset is not None
        CONSOLE.print("Setting up training dataset...")
        if self.config.patch_size > 1:
            CONSOLE.print("[bold yellow]TomatoDataManager samples single pixels; patch_size is ignored.")
        self.train_pool = self._pool(self.train_dataset, "train")
        self.train_multiscale_cameras = multiscale_cameras(self.train_dataset.cameras, self.scales)
        self.train_pixel_sampler = self._get_pixel_sampler(self.train_dataset, self.config.train_num_rays_per_batch)
        self.train_ray_generator = RayGenerator(self.train_multiscale_cameras.to(self.device))

    def setup_eval(self):
        """Builds the eval pool (for ``next_eval``) and nerfstudio's full-image eval dataloaders."""
        assert self.eval_dataset is not None
        CONSOLE.print("Setting up evaluation dataset...")
        self.eval_pool = self._pool(self.eval_dataset, self.test_split)
        self.eval_multiscale_cameras = multiscale_cameras(self.eval_dataset.cameras, self.scales)
        self.eval_pixel_sampler = self._get_pixel_sampler(self.eval_dataset, self.config.eval_num_rays_per_batch)
        self.eval_ray_generator = RayGenerator(self.eval_multiscale_cameras.to(self.device))
        self.fixed_indices_eval_dataloader = FixedIndicesEvalDataloader(
            input_dataset=self.eval_dataset, device=self.device, num_workers=self.world_size * 4
        )
        self.eval_dataloader = RandIndicesEvalDataloader(
            input_dataset=self.eval_dataset, device=self.device, num_workers=self.world_size * 4
        )

    def _sample(self, pool: PixelPool, ray_generator: RayGenerator, num_rays: int) -> Tuple[RayBundle, Dict]:
        """Uniform pixels over the pool -> (rays, batch); see :meth:`next_train` for the batch keys."""
        return self._rays_of(pool, ray_generator, pool.sample(num_rays))

    def _pixels_through_plant_box(self, pool: PixelPool, ray_generator: RayGenerator, num_rays: int) -> Tensor:
        """``num_rays`` uniform full-resolution pixels whose rays cross the plant box (ns-export's training rays: a
        coarser scale's wide footprint blurs the surface it gives a point of, and a ray that misses the box cannot
        give a plant point while rendering it is most of an export's time), drawn in rounds of candidates; after 64
        rounds (a box almost no camera sees) what was found, padded with plain draws."""
        aabb = self._plant_aabb()
        if aabb is None:
            return pool.sample_finest(num_rays)
        box = aabb.flatten().to(self.device)
        found: List[Tensor] = []
        count = 0
        for _ in range(64):
            flat = pool.sample_finest(num_rays)
            block, y, x = pool.locate(flat)
            rays = ray_generator(torch.stack([block, y, x], dim=-1).to(self.device))
            t_min, _ = intersect_aabb(rays.origins.reshape(-1, 3), rays.directions.reshape(-1, 3), box, invalid_value=_MISSED)
            hits = flat[(t_min < _MISSED).cpu()]
            found.append(hits)
            count += len(hits)
            if count >= num_rays:
                break
        else:
            found.append(pool.sample_finest(num_rays))
        return torch.cat(found)[:num_rays]

    def _rays_of(self, pool: PixelPool, ray_generator: RayGenerator, flat: Tensor) -> Tuple[RayBundle, Dict]:
        """The rays and batch of the pool's pixels ``flat``."""
        block, y, x = pool.locate(flat)
        indices = torch.stack([block, y, x], dim=-1)
        ray_bundle = ray_generator(indices.to(self.device))
        # Embeddings and the camera optimiser index training images, not (scale, image) blocks.
        ray_bundle.camera_indices = pool.block_images[block].unsqueeze(-1).to(self.device)
        batch: Dict[str, Tensor] = {
            "loss_weight": pool.block_loss_weights[block].unsqueeze(-1),
            "scale": pool.block_scales[block],
            "indices": indices,
        }
        if pool.colors is not None:
            batch["image"] = pool.colors[flat].float() / 255.0
        if pool.masks is not None:
            batch["mask"] = pool.masks[flat].float().unsqueeze(-1)
        return ray_bundle, {key: value.to(self.device) for key, value in batch.items()}

    def next_train(self, step: int) -> Tuple[RayBundle, Dict]:
        """``train_pixel_sampler.num_rays_per_batch`` rays drawn uniformly over every pixel at every scale.

        Batch keys (N rays, all on the data manager's device):
            image [N, 3 or 4]: ground-truth colour in [0, 1] (RGBA, straight alpha, when the images are RGBA);
                only in training (outside it the pool holds no colours);
            mask [N, 1]: 1 on the plant, 0 on the background (only when the scene has masks);
            loss_weight [N, 1]: s^p (p = scale_loss_exponent; 2: full-res area of the pixel), mean 1 over the pool;
            scale [N] (int64): the downscale factor s of each ray;
            indices [N, 3] (int64): (multiscale camera index, y, x), as nerfstudio's pixel sampler;
            sfm_depth_rays (RayBundle of M = ``sfm_depth_rays_per_batch`` rays through SfM observations, full
                resolution, exact sub-pixel (u, v)) and sfm_depth [M, 1] (their target distance along the unit
                direction, dataparser units): only when the scene model has SfM depth.
        ``ray_bundle.camera_indices`` holds the training-image index (as nerfstudio's rays do), and
        ``ray_bundle.pixel_area`` the pixel's footprint at its scale.
        """
        self.train_count += 1
        assert self.train_pool is not None and self.train_pixel_sampler is not None
        num_rays = self.train_pixel_sampler.num_rays_per_batch
        if self.is_training:
            ray_bundle, batch = self._sample(self.train_pool, self.train_ray_generator, num_rays)
        else:  # ns-export (test mode): only rays that can land on the plant
            flat = self._pixels_through_plant_box(self.train_pool, self.train_ray_generator, num_rays)
            ray_bundle, batch = self._rays_of(self.train_pool, self.train_ray_generator, flat)
        if self.train_sparse_depth is not None:
            depth_rays, target = self.train_sparse_depth.sample(self.config.sfm_depth_rays_per_batch)
            batch["sfm_depth_rays"] = depth_rays.to(self.device)
            batch["sfm_depth"] = target.to(self.device)
        return ray_bundle, batch

    def next_eval(self, step: int) -> Tuple[RayBundle, Dict]:
        """Like :meth:`next_train`, from the eval images (pixel keys only)."""
        self.eval_count += 1
        assert self.eval_pool is not None and self.eval_pixel_sampler is not None
        return self._sample(self.eval_pool, self.eval_ray_generator, self.eval_pixel_sampler.num_rays_per_batch)
