"""Tomato-NeRF's data manager: multiscale, mask-aware ray batches and the plant box (paper section IV.A).

Training pixels come from an in-memory pool of every training image at every scale s (area filter; masks
by majority vote), drawn uniformly over the whole pool -- plant and background alike -- with the cameras
rescaled by 1/s, so ``ray_bundle.pixel_area`` is the footprint of the pixel at its scale (Mip-NeRF's
multiscale training). Loss weights s^2 (normalised to mean 1) give every scale the same total weight
(``scale_loss_exponent`` = 2; 0 weighs every pixel alike).

It also puts the plant's bounding box in the datasets' metadata (visual hull of the masks, or robust
bounds of SfM points), for the model to sample in, and, when transforms.json frames carry ``sparse_depth_path``
(``tomato-nerf process-data``), appends SfM depth rays to every training batch (see :mod:`.sparse_depth`).
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Callable, Dict, Iterator, List, Literal, Optional, Tuple, Type, TypeVar, Union

import torch
from jaxtyping import Bool, UInt8
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from torch import Tensor

from nerfstudio.cameras.rays import RayBundle
from nerfstudio.configs.dataparser_configs import AnnotatedDataParserUnion
from nerfstudio.data.datamanagers.base_datamanager import VanillaDataManager, VanillaDataManagerConfig
from nerfstudio.data.dataparsers.nerfstudio_dataparser import NerfstudioDataParserConfig
from nerfstudio.data.datasets.base_dataset import InputDataset
from nerfstudio.data.scene_box import SceneBox
from nerfstudio.data.utils.data_utils import get_image_mask_tensor_from_path
from nerfstudio.data.utils.dataloaders import FixedIndicesEvalDataloader, RandIndicesEvalDataloader
from nerfstudio.model_components.ray_generators import RayGenerator
from nerfstudio.utils.rich_utils import CONSOLE

from tomato_nerf.data import plant_box as box_math
from tomato_nerf.data.multiscale import max_downscale_mask, multiscale_cameras
from tomato_nerf.data.pixel_pool import PixelPool, build_pixel_pool
from tomato_nerf.data.sparse_depth import SparseDepthSampler, cat_ray_bundles, inside_box, load_sparse_depth
from tomato_nerf.errors import InputError
from tomato_nerf.validation import reads_nerfstudio_data, validate_scene

PlantBoxSource = Literal["auto", "masks", "sfm", "none"]
View = Tuple[UInt8[Tensor, "h w c"], Optional[Bool[Tensor, "h w"]]]
T = TypeVar("T")


@dataclass
class TomatoDataManagerConfig(VanillaDataManagerConfig):
    """Multiscale pixel pool + plant box on top of nerfstudio's VanillaDataManager."""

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
    """SfM depth rays appended to each training batch when frames have sparse_depth_path files (0 = off)."""
    sfm_depth_plant_box_only: bool = True
    """Keep only the SfM observations whose point lies in the plant box (the plant field cannot fit the others)."""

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


def _ordered_parallel(function: Callable[[int], T], count: int, workers: int = 4, window: int = 16) -> Iterator[T]:
    """``function(0..count-1)`` on a thread pool, yielded in order, at most ``window`` results held at once."""
    with ThreadPoolExecutor(max_workers=workers) as executor:
        for start in range(0, count, window):
            yield from executor.map(function, range(start, min(start + window, count)))


def load_view(dataset: InputDataset, index: int) -> View:
    """One image (uint8, as nerfstudio's dataset prepares it) and its plant mask, at the dataset's resolution.

    The mask is the ``mask_path`` file when the dataparser found one, else the alpha channel > 0.5 of an
    RGBA image, else None. Like ``InputDataset.get_data``, RGBA is composited on the dataparser's
    ``alpha_color`` when it has one (kept RGBA otherwise) and ``mask_color`` fills the masked-out pixels.
    """
    outputs = dataset._dataparser_outputs
    image = torch.from_numpy(dataset.get_numpy_image(index))
    mask: Optional[Tensor] = None
    if outputs.mask_filenames is not None:
        mask = get_image_mask_tensor_from_path(outputs.mask_filenames[index], scale_factor=dataset.scale_factor)[..., 0]
    elif image.shape[-1] == 4:
        mask = image[..., 3] > 127  # alpha / 255 > 0.5
    if outputs.alpha_color is not None and image.shape[-1] == 4:
        alpha = image[..., 3:].float() / 255.0
        blended = image[..., :3].float() * alpha + 255.0 * outputs.alpha_color.float() * (1.0 - alpha)
        image = (blended + 0.5).clamp(0, 255).to(torch.uint8)
    if dataset.mask_color and outputs.mask_filenames is not None and mask is not None:
        fill = (torch.tensor(dataset.mask_color, dtype=torch.float32) * 255.0 + 0.5).to(torch.uint8)
        image = torch.where(mask[..., None], image, fill[: image.shape[-1]].expand_as(image))
    return image, mask


def _progress() -> Progress:
    return Progress(
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        TimeElapsedColumn(),
        MofNCompleteColumn(),
        console=CONSOLE,
        transient=True,
    )


class TomatoDataManager(VanillaDataManager):
    """VanillaDataManager whose batches come from a multiscale pixel pool (see the module docstring).

    Attributes beyond nerfstudio's:
        train_pool, eval_pool: the :class:`PixelPool` of each split (absent in ``inference`` mode).
        train_sparse_depth: the SfM depth observations of the training images and their ray maker (None when the
            scene has none, ``sfm_depth_rays_per_batch`` is 0, or in ``inference`` mode).
        train_multiscale_cameras, eval_multiscale_cameras: the cameras at every scale, scale-major
            (index ``k * N + i`` = image i at ``scales[k]``); ``batch["indices"][:, 0]`` indexes them.
    """

    config: TomatoDataManagerConfig
    train_pool: Optional[PixelPool] = None
    eval_pool: Optional[PixelPool] = None
    train_sparse_depth: Optional[SparseDepthSampler] = None

    def __init__(
        self,
        config: TomatoDataManagerConfig,
        device: Union[torch.device, str] = "cpu",
        test_mode: Literal["test", "val", "inference"] = "val",
        world_size: int = 1,
        local_rank: int = 0,
        **kwargs,
    ):
        if reads_nerfstudio_data(config.dataparser):  # one clear line for a broken scene, before nerfstudio reads it
            split = "test" if test_mode in ("test", "inference") else "val"
            validate_scene(config.data if config.data is not None else config.dataparser.data, splits=("train", split))
        self.scales = config.active_scales()  # setup_train (called by the base constructor) needs it
        if not 0.0 <= config.scale_loss_exponent <= 4.0:  # also refuses nan
            raise InputError(
                f"bad --pipeline.datamanager.scale-loss-exponent {config.scale_loss_exponent}",
                fix="give a number from 0 (every pixel alike) to 2 (Mip-NeRF's area weighting); 4 at most",
            )
        super().__init__(config, device=device, test_mode=test_mode, world_size=world_size, local_rank=local_rank, **kwargs)
        self._attach_plant_box()

    # ----------------------------------------------------------------------------------------- pools
    def _build_pool(self, dataset: InputDataset, split: str) -> PixelPool:
        count = len(dataset)
        cameras = dataset.cameras
        heights = [int(h) for h in cameras.height.view(-1)]
        widths = [int(w) for w in cameras.width.view(-1)]
        start = time.perf_counter()
        with _progress() as progress:
            task = progress.add_task(f"[green]Loading {split} images at scales {list(self.scales)}", total=count)

            def views() -> Iterator[View]:
                for view in _ordered_parallel(lambda index: load_view(dataset, index), count):
                    yield view
                    progress.advance(task)

            try:
                pool = build_pixel_pool(views(), heights, widths, self.scales, self.config.scale_loss_exponent)
            except ValueError as error:
                raise InputError(f"cannot build the {split} pixel pool: {error}", path=self.config.data) from error
        if pool.masks is not None and bool(pool.masks.all()) and dataset._dataparser_outputs.mask_filenames is None:
            pool.masks = None  # an alpha channel that is opaque everywhere says nothing about the plant
        size_mb = (pool.colors.numel() + (pool.masks.numel() if pool.masks is not None else 0)) / 2**20
        CONSOLE.log(
            f"{split}: {count} images x scales {list(self.scales)} = {pool.num_pixels:,} pixels "
            f"({size_mb:.0f} MiB, masks: {'yes' if pool.masks is not None else 'no'}) in {time.perf_counter() - start:.1f}s"
        )
        return pool

    def setup_train(self):
        """Builds the training pool, the multiscale cameras and their ray generator."""
        assert self.train_dataset is not None
        CONSOLE.print("Setting up training dataset...")
        if self.config.patch_size > 1:
            CONSOLE.print("[bold yellow]TomatoDataManager samples single pixels; patch_size is ignored.")
        self.train_sparse_depth = self._load_sparse_depth()  # before the images: a bad file stops at once
        self.train_pool = self._build_pool(self.train_dataset, "train")
        self.train_multiscale_cameras = multiscale_cameras(self.train_dataset.cameras, self.scales)
        self.train_pixel_sampler = self._get_pixel_sampler(self.train_dataset, self.config.train_num_rays_per_batch)
        self.train_ray_generator = RayGenerator(self.train_multiscale_cameras.to(self.device))

    def _load_sparse_depth(self) -> Optional[SparseDepthSampler]:
        """The training frames' SfM depth (nerfstudio-data scenes with sparse_depth_path), or None."""
        if self.config.sfm_depth_rays_per_batch <= 0 or not reads_nerfstudio_data(self.dataparser_config):
            return None
        assert self.train_dataset is not None
        observations = load_sparse_depth(
            self.dataparser_config.data, self.train_dataparser_outputs, self.train_dataset.cameras
        )
        if observations is None:
            return None
        return SparseDepthSampler(observations, self.train_dataset.cameras, device=self.device)

    def setup_eval(self):
        """Builds the eval pool (for ``next_eval``) and nerfstudio's full-image eval dataloaders."""
        assert self.eval_dataset is not None
        CONSOLE.print("Setting up evaluation dataset...")
        self.eval_pool = self._build_pool(self.eval_dataset, self.test_split)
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
        flat = pool.sample(num_rays)
        block, y, x = pool.locate(flat)
        indices = torch.stack([block, y, x], dim=-1)
        ray_bundle = ray_generator(indices.to(self.device))
        # Embeddings and the camera optimiser index training images, not (scale, image) blocks.
        ray_bundle.camera_indices = pool.block_images[block].unsqueeze(-1).to(self.device)
        batch: Dict[str, Tensor] = {
            "image": pool.colors[flat].float() / 255.0,
            "loss_weight": pool.block_loss_weights[block].unsqueeze(-1),
            "scale": pool.block_scales[block],
            "indices": indices,
        }
        if pool.masks is not None:
            batch["mask"] = pool.masks[flat].float().unsqueeze(-1)
        return ray_bundle, {key: value.to(self.device) for key, value in batch.items()}

    def _append_sparse_depth(self, ray_bundle: RayBundle, batch: Dict) -> Tuple[RayBundle, Dict]:
        """Appends ``sfm_depth_rays_per_batch`` SfM depth rays; adds ``sfm_depth`` and ``sfm_depth_valid``."""
        assert self.train_sparse_depth is not None
        depth_rays, target = self.train_sparse_depth.sample(self.config.sfm_depth_rays_per_batch)
        num_pixels = len(ray_bundle)
        batch["sfm_depth"] = torch.cat([torch.zeros((num_pixels, 1), device=target.device), target]).to(self.device)
        batch["sfm_depth_valid"] = torch.cat(
            [torch.zeros((num_pixels, 1), device=target.device), torch.ones_like(target)]
        ).to(self.device)
        return cat_ray_bundles(ray_bundle, depth_rays.to(self.device)), batch

    def next_train(self, step: int) -> Tuple[RayBundle, Dict]:
        """``train_pixel_sampler.num_rays_per_batch`` rays drawn uniformly over every pixel at every scale.

        Batch keys (N rays, all on the data manager's device):
            image [N, 3 or 4]: ground-truth colour in [0, 1] (RGBA, straight alpha, when the images are RGBA);
            mask [N, 1]: 1 on the plant, 0 on the background (only when the scene has masks);
            loss_weight [N, 1]: s^p (p = scale_loss_exponent; 2: full-res area of the pixel), mean 1 over the pool;
            scale [N] (int64): the downscale factor s of each ray;
            indices [N, 3] (int64): (multiscale camera index, y, x), as nerfstudio's pixel sampler.
        ``ray_bundle.camera_indices`` holds the training-image index (as nerfstudio's rays do), and
        ``ray_bundle.pixel_area`` the pixel's footprint at its scale.

        With SfM depth (``metadata["has_sfm_depth"]``), M = ``sfm_depth_rays_per_batch`` rays through SfM
        observations (full resolution, exact sub-pixel (u, v)) follow the N pixel rays in ``ray_bundle``
        (N + M rays), and the batch gains, over all N + M rays:
            sfm_depth [N + M, 1]: target distance along the unit ray direction (dataparser units), 0 on pixel rays;
            sfm_depth_valid [N + M, 1]: 1 on the M depth rays, 0 on the N pixel rays.
        The pixel-ray keys above keep N rows: the image rays are the first ``len(batch["image"])`` outputs.
        """
        self.train_count += 1
        assert self.train_pool is not None and self.train_pixel_sampler is not None
        ray_bundle, batch = self._sample(
            self.train_pool, self.train_ray_generator, self.train_pixel_sampler.num_rays_per_batch
        )
        if self.train_sparse_depth is not None and self.train_dataset.metadata.get("has_sfm_depth", False):
            ray_bundle, batch = self._append_sparse_depth(ray_bundle, batch)
        return ray_bundle, batch

    def next_eval(self, step: int) -> Tuple[RayBundle, Dict]:
        """Like :meth:`next_train`, from the eval images (same keys)."""
        self.eval_count += 1
        assert self.eval_pool is not None and self.eval_pixel_sampler is not None
        return self._sample(self.eval_pool, self.eval_ray_generator, self.eval_pixel_sampler.num_rays_per_batch)

    def next_eval_image(self, step: int):
        """nerfstudio's random full eval image; adds ``mask`` [H, W, 1] (float) when it comes from the alpha channel."""
        camera, batch = super().next_eval_image(step)
        if "mask" not in batch and self.eval_dataset.metadata.get("has_masks", False):
            _, mask = load_view(self.eval_dataset, int(batch["image_idx"]))
            if mask is not None:
                batch["mask"] = mask.float().unsqueeze(-1).to(self.device)
        return camera, batch

    # ------------------------------------------------------------------------------------- plant box
    def _box_reference_dataset(self) -> InputDataset:
        """The training images as training saw them.

        In ``inference`` mode nerfstudio forces the dataparser's downscale factor to 1 (full-size images), which
        would change the hull's masks and the per-pixel footprint the model is built from; a fresh dataparser
        with the configured (or automatic) factor gives back exactly what training used.
        """
        if self.test_mode != "inference":
            return self.train_dataset
        outputs = self.dataparser_config.setup().get_dataparser_outputs(split="train")
        return self.dataset_type(dataparser_outputs=outputs, scale_factor=self.config.camera_res_scale_factor)

    def _full_res_masks(self, dataset: InputDataset) -> Iterator[Optional[Tensor]]:
        """Training masks at full resolution, from the pool when it holds scale 1, else from the files."""
        pool = self.train_pool if dataset is self.train_dataset else None
        if pool is not None and 1 in self.scales:
            if pool.masks is None:
                return
            first = self.scales.index(1) * len(dataset)
            for index in range(len(dataset)):
                block = first + index
                start, stop = int(pool.offsets[block]), int(pool.offsets[block + 1])
                yield pool.masks[start:stop].reshape(int(pool.heights[block]), int(pool.widths[block]))
            return
        if pool is not None and pool.masks is None:
            return
        yield from (mask for _, mask in _ordered_parallel(lambda index: load_view(dataset, index), len(dataset)))

    def _hull_masks(self, dataset: InputDataset) -> Optional[Tuple[List[Tensor], Tensor]]:
        """Masks max-pooled to at most ~8 x hull_resolution px per side, and the matching (fx, fy, cx, cy)."""
        cameras = dataset.cameras
        masks: List[Tensor] = []
        factors: List[int] = []
        for mask in self._full_res_masks(dataset):
            if mask is None:
                return None
            factor = max(1, max(mask.shape) // (8 * self.config.hull_resolution))
            masks.append(max_downscale_mask(mask, factor))
            factors.append(factor)
        if not masks or all(bool(mask.all()) for mask in masks):
            return None  # no masks, or opaque alpha everywhere
        factor_tensor = torch.tensor(factors, dtype=torch.float32)[:, None]
        intrinsics = torch.cat([cameras.fx, cameras.fy, cameras.cx, cameras.cy], dim=-1).cpu() / factor_tensor
        return masks, intrinsics

    def _hull_box(self, dataset: InputDataset, masks: List[Tensor], intrinsics: Tensor) -> Tuple[Optional[Tensor], str]:
        """Plant box (before the margin) from the visual hull, and a sentence saying how it was found."""
        start = time.perf_counter()
        aabb = dataset.scene_box.aabb.float().cpu()
        c2ws = dataset.cameras.camera_to_worlds.float().cpu()
        resolution = self.config.hull_resolution
        occupancy = box_math.visual_hull(
            aabb,
            resolution,
            c2ws,
            intrinsics,
            masks,
            min_views=min(2, len(masks)),
            min_view_fraction=self.config.hull_min_view_fraction,
        )
        box = box_math.occupancy_bounds(occupancy, aabb)
        seconds = time.perf_counter() - start
        occupied = int(occupancy.sum())
        if box is None:
            return None, f"the masks' visual hull is empty ({len(masks)} cameras, {resolution}^3 voxels)"
        return box, (
            f"visual hull of {len(masks)} masks: {occupied} of {resolution}^3 voxels occupied ({seconds:.1f}s)"
        )

    def _sfm_box(self) -> Tuple[Optional[Tensor], str]:
        points = self.train_dataparser_outputs.metadata.get("points3D_xyz")
        if points is None or len(points) == 0:
            return None, "no SfM points (the dataparser needs load_3D_points=True and ply_file_path in transforms.json)"
        return box_math.percentile_bounds(points.float()), f"1st-99th percentiles of {len(points)} SfM points"

    def _restrict_sparse_depth(self, plant_box: Optional[SceneBox]) -> str:
        """Drops SfM observations outside the plant box (when asked and there is one); says what is left."""
        sampler = self.train_sparse_depth
        if self.test_mode == "inference":
            return "not loaded in inference mode"
        if self.config.sfm_depth_rays_per_batch <= 0:
            return "off (sfm_depth_rays_per_batch = 0)"
        if sampler is None:
            return "none (no training frame has sparse_depth_path)"
        total = len(sampler)
        if plant_box is not None and self.config.sfm_depth_plant_box_only and total > 0:
            keep = inside_box(sampler.points(), plant_box.aabb.float().cpu())
            sampler.observations = sampler.observations.subset(keep)
        kept = len(sampler)
        if kept == 0:
            self.train_sparse_depth = None
            return f"none of {total} observations is in the plant box" if total else "the files hold no observations"
        where = f", {kept} of {total} in the plant box" if kept != total else ""
        return f"{kept} observations from {sampler.observations.num_files} frames{where}"

    def _attach_plant_box(self) -> None:
        """Computes the plant box and writes the metadata keys into both datasets (see the report in CONSOLE)."""
        source = self.config.plant_box_source
        reference = self._box_reference_dataset()
        scene_aabb = reference.scene_box.aabb.float().cpu()
        hull_inputs = self._hull_masks(reference)
        has_masks = hull_inputs is not None
        box: Optional[Tensor] = None
        chosen = "none"
        reasons: List[str] = []
        if source in ("auto", "masks"):
            if hull_inputs is None:
                reasons.append("no masks (no mask_path, no alpha channel)")
            else:
                box, why = self._hull_box(reference, *hull_inputs)
                reasons.append(why)
                chosen = "masks" if box is not None else "none"
            if source == "masks" and box is None:
                raise InputError(
                    f"plant_box_source=masks but {reasons[-1]}",
                    path=self.config.data,
                    fix="give masks (mask_path per frame, or RGBA images) that match the poses, or use plant_box_source auto",
                )
        if box is None and source in ("auto", "sfm"):
            box, why = self._sfm_box()
            reasons.append(why)
            chosen = "sfm" if box is not None else "none"
            if source == "sfm" and box is None:
                raise InputError(f"plant_box_source=sfm but {why}", path=self.config.data)
        if source == "none":
            reasons.append("plant_box_source=none")
        plant_box = None
        if box is not None:
            plant_box = SceneBox(aabb=box_math.expand_box(box, self.config.plant_box_margin, clip_to=scene_aabb))
        centre = (plant_box.aabb if plant_box is not None else scene_aabb).mean(dim=0)
        cameras = reference.cameras
        footprint = box_math.pixel_footprint(
            cameras.camera_to_worlds[:, :3, 3].float().cpu(), cameras.fx[:, 0].float().cpu(), centre
        )
        reason = "; ".join(reasons)
        depth_report = self._restrict_sparse_depth(plant_box)
        metadata = {
            "plant_box": plant_box,
            "plant_box_source": chosen,
            "plant_box_reason": reason,
            "has_masks": has_masks,
            # RGBA images carry their own background (alpha); the model then needs no background field
            "has_alpha": len(reference) > 0 and reference.get_numpy_image(0).shape[-1] == 4,
            "pixel_footprint": footprint,
            "scales": tuple(self.scales),
            "has_sfm_depth": self.train_sparse_depth is not None,
        }
        for dataset in (self.train_dataset, self.eval_dataset):
            if dataset is not None:
                dataset.metadata.update(metadata)
        if plant_box is not None:
            low, high = plant_box.aabb.tolist()
            fraction = float(torch.prod(plant_box.aabb[1] - plant_box.aabb[0]) / torch.prod(scene_aabb[1] - scene_aabb[0]))
            CONSOLE.log(
                f"Plant box from {chosen} ({reason}): "
                f"[{', '.join(f'{v:.3f}' for v in low)}] .. [{', '.join(f'{v:.3f}' for v in high)}], "
                f"{fraction:.1%} of the scene box; pixel footprint {footprint:.2e}"
            )
        else:
            CONSOLE.log(f"No plant box ({reason}); pixel footprint {footprint:.2e} at the scene-box centre")
        if self.test_mode != "inference":
            CONSOLE.log(f"SfM depth: {depth_report}")
