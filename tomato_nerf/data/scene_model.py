"""What a scene requires, decided once per scene and stored with the run (paper section IV.A).

:func:`decide_scene_model` looks at the training data once -- the masks' visual hull (or the SfM points)
gives the plant box, the cameras give the pixel footprint at the plant, the images say whether they carry
masks or alpha, the SfM depth files say whether any observation lands in the box -- and returns a
:class:`SceneModel`. ``ns-train`` computes it in ``TomatoTrainerConfig.save_config`` and stores it in the
data manager's config, so it is written into the run's ``config.yml``; ``ns-eval``, ``ns-export`` and
``ns-viewer`` read it back from there and never open the training masks again.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import List, Literal, Optional, Protocol, Tuple

import torch
from jaxtyping import Float
from torch import Tensor

from nerfstudio.data.scene_box import SceneBox
from nerfstudio.utils.rich_utils import CONSOLE

from tomato_nerf.data import plant_box as box_math
from tomato_nerf.data.background_depth import background_evidence, dilate
from tomato_nerf.data.multiscale import area_downscale, max_downscale_mask
from tomato_nerf.data.plant_dataset import PlantDataset
from tomato_nerf.data.sparse_depth import SparseDepthSampler, inside_box, load_sparse_depth
from tomato_nerf.errors import InputError

Corner = Tuple[float, float, float]
PlantBoxSource = Literal["auto", "masks", "sfm", "none"]
BackgroundModel = Literal["direction", "volume", "none"]
BACKGROUND_VIEWS = 24
"""Views (evenly spaced) the background test looks at, as thumbnails of at most BACKGROUND_THUMBNAIL px."""
BACKGROUND_THUMBNAIL = 128


class SceneModelSettings(Protocol):
    """The data manager's settings the scene model is decided with
    (:class:`~tomato_nerf.data.multiscale_datamanager.TomatoDataManagerConfig` has them all)."""

    data: Optional[Path]
    plant_box_source: PlantBoxSource
    plant_box_margin: float
    hull_resolution: int
    hull_min_view_fraction: float
    sfm_depth_rays_per_batch: int
    sfm_depth_plant_box_only: bool


@dataclass(frozen=True)
class SceneModel:
    """The per-scene facts the model's shape depends on (plain values: they are written into config.yml)."""

    plant_box: Optional[Tuple[Corner, Corner]]
    """(min, max) corners of the plant box in the dataparser's frame (margin included); None = no box."""
    plant_box_source: str
    """Where the box came from: "masks" (visual hull), "sfm" (SfM points) or "none"."""
    reason: str
    """One sentence per source tried, saying what it gave."""
    has_masks: bool
    """The scene has plant masks (mask files, or an RGBA alpha channel that is not opaque everywhere)."""
    has_alpha: bool
    """The images are RGBA: they carry their own background."""
    pixel_footprint: float
    """Median over cameras of distance(camera, box centre) / fx: the world size of a training pixel at the plant."""
    sfm_depth_observations: int = 0
    """SfM depth observations the depth term can use (those in the plant box when restricted to it); 0 = off."""
    background: BackgroundModel = "direction"
    """What is behind the plant box: "direction" (far: colour by ray direction only), "volume" (near, with
    parallax: a contracted 3D field) or "none" (no masks / RGBA: no separate background). Runs stored before
    this field existed load as "direction", the model they were trained with."""
    background_reason: str = ""
    """Why (the direction-consistency test's numbers, :mod:`.background_depth`)."""

    @property
    def has_sfm_depth(self) -> bool:
        return self.sfm_depth_observations > 0

    def plant_scene_box(self) -> Optional[SceneBox]:
        """The plant box as nerfstudio's SceneBox (None without one)."""
        if self.plant_box is None:
            return None
        return SceneBox(aabb=torch.tensor(self.plant_box, dtype=torch.float32))

    def describe(self) -> str:
        """One line for the log: the box, where it came from and why, and the footprint."""
        if self.plant_box is None:
            return f"No plant box ({self.reason}); pixel footprint {self.pixel_footprint:.2e}"
        low, high = self.plant_box
        return (
            f"Plant box from {self.plant_box_source} ({self.reason}): [{', '.join(f'{v:.3f}' for v in low)}] .. "
            f"[{', '.join(f'{v:.3f}' for v in high)}]; pixel footprint {self.pixel_footprint:.2e}; "
            f"background {self.background} ({self.background_reason})"
        )


@dataclass
class _Thumbnails:
    """A few evenly spaced views at thumbnail size (images 0..1, masks) for the background test."""

    indices: List[int]
    images: List[Tensor]
    masks: List[Tensor]
    factors: List[int]


def _hull_masks(
    dataset: PlantDataset, hull_resolution: int, thumbnails: Optional[_Thumbnails] = None
) -> Optional[Tuple[List[Tensor], Tensor, Tensor]]:
    """Masks max-pooled to at most ~8 x hull_resolution px per side with the matching camera-to-worlds and
    (fx, fy, cx, cy) per camera; None when the scene has no masks, or only an alpha channel that is opaque
    everywhere. Empty masks are left out: one would carve away every voxel its camera sees (the content checks
    warn about them), so a few of them would make the hull empty. ``thumbnails`` is filled on the way (the
    images are decoded once for both)."""
    masks: List[Tensor] = []
    factors: List[int] = []
    wanted = set(thumbnails.indices) if thumbnails is not None else set()
    for index, (image, mask) in enumerate(dataset.views()):
        if mask is None:
            return None
        factor = max(1, max(mask.shape) // (8 * hull_resolution))
        masks.append(max_downscale_mask(mask, factor))
        factors.append(factor)
        if index in wanted and thumbnails is not None:
            scale = max(1, math.ceil(max(mask.shape) / BACKGROUND_THUMBNAIL))
            small = area_downscale(image[..., :3], scale).float() / 255.0
            thumbnails.images.append(small)
            thumbnails.masks.append(max_downscale_mask(mask, scale)[: small.shape[0], : small.shape[1]])
            thumbnails.factors.append(scale)
    if not masks or (not dataset.has_mask_files and all(bool(mask.all()) for mask in masks)):
        return None
    cameras = dataset.cameras
    intrinsics = torch.cat([cameras.fx, cameras.fy, cameras.cx, cameras.cy], dim=-1).cpu()
    intrinsics = intrinsics / torch.tensor(factors, dtype=torch.float32)[:, None]
    keep = [index for index, mask in enumerate(masks) if bool(mask.any())]
    return [masks[i] for i in keep], cameras.camera_to_worlds.float().cpu()[keep], intrinsics[keep]


def _hull_box(
    dataset: PlantDataset, masks: List[Tensor], c2ws: Tensor, intrinsics: Tensor, resolution: int, min_view_fraction: float
) -> Tuple[Optional[Float[Tensor, "2 3"]], str]:
    """Plant box (before the margin) from the visual hull, and a sentence saying how it was found."""
    start = time.perf_counter()
    if not masks:
        return None, "every mask is empty"
    occupancy = box_math.visual_hull(
        dataset.scene_box.aabb.float().cpu(),
        resolution,
        c2ws,
        intrinsics,
        masks,
        min_views=min(2, len(masks)),
        min_view_fraction=min_view_fraction,
    )
    box = box_math.occupancy_bounds(occupancy, dataset.scene_box.aabb.float().cpu())
    if box is None:
        return None, f"the masks' visual hull is empty ({len(masks)} cameras, {resolution}^3 voxels)"
    seconds = time.perf_counter() - start
    return box, f"visual hull of {len(masks)} masks: {int(occupancy.sum())} of {resolution}^3 voxels occupied ({seconds:.1f}s)"


def _sfm_box(dataset: PlantDataset) -> Tuple[Optional[Float[Tensor, "2 3"]], str]:
    points = dataset.metadata.get("points3D_xyz")
    if points is None or len(points) == 0:
        return None, "no SfM points (the dataparser needs load_3D_points=True and ply_file_path in transforms.json)"
    return box_math.percentile_bounds(points.float()), f"1st-99th percentiles of {len(points)} SfM points"


def _sfm_depth_observations(
    config: SceneModelSettings, dataset: PlantDataset, plant_box: Optional[Float[Tensor, "2 3"]]
) -> Tuple[int, str]:
    """How many SfM depth observations the depth term gets, and a sentence saying why."""
    if config.sfm_depth_rays_per_batch <= 0:
        return 0, "off (sfm_depth_rays_per_batch = 0)"
    sampler = load_sfm_depth_sampler(config, dataset, plant_box)
    if sampler is None:
        return 0, "none (no training frame has sparse_depth_path, or none of its observations is in the plant box)"
    return len(sampler), f"{len(sampler)} observations from {sampler.observations.num_files} frames"


def load_sfm_depth_sampler(
    config: SceneModelSettings,
    dataset: PlantDataset,
    plant_box: Optional[Float[Tensor, "2 3"]],
    device: str = "cpu",
) -> Optional[SparseDepthSampler]:
    """The training frames' SfM depth rays, restricted to the plant box when asked; None when there are none."""
    if config.sfm_depth_rays_per_batch <= 0:
        return None
    observations = load_sparse_depth(Path(config.data), dataset.image_filenames, dataset.dataparser_scale, dataset.cameras)
    if observations is None:
        return None
    sampler = SparseDepthSampler(observations, dataset.cameras, device=device)
    if plant_box is not None and config.sfm_depth_plant_box_only and len(sampler) > 0:
        sampler.observations = sampler.observations.subset(inside_box(sampler.points(), plant_box.float().cpu()))
    return sampler if len(sampler) > 0 else None


def _masks_disagree(config: SceneModelSettings, why: str) -> InputError:
    return InputError(
        f"the masks do not agree with the cameras: {why}",
        path=config.data,
        fix="check that each mask belongs to its image and that transform_matrix is camera-to-world "
        "in nerfstudio's OpenGL axes (or use --pipeline.datamanager.plant-box-source sfm)",
    )


def _evenly_spaced(count: int, wanted: int) -> List[int]:
    """At most ``wanted`` indices of 0..count-1, first and last included, evenly spaced."""
    return sorted({round(k * (count - 1) / max(wanted - 1, 1)) for k in range(min(wanted, count))})


def _decide_background(
    dataset: PlantDataset, thumbnails: _Thumbnails, has_masks: bool, has_alpha: bool, box: Optional[Tensor]
) -> Tuple[BackgroundModel, str]:
    """direction / volume from the direction-consistency test of :mod:`.background_depth`, on the thumbnails."""
    if has_alpha:
        return "none", "RGBA images carry their own background"
    if not has_masks or box is None:
        return "none", "no plant masks: one field covers the whole scene"
    cameras = dataset.cameras
    c2ws = cameras.camera_to_worlds.float().cpu()[thumbnails.indices]
    intrinsics = torch.cat([cameras.fx, cameras.fy, cameras.cx, cameras.cy], dim=-1).float().cpu()[thumbnails.indices]
    intrinsics = intrinsics / torch.tensor(thumbnails.factors, dtype=torch.float32)[:, None]
    masks = [dilate(mask, 2) for mask in thumbnails.masks]
    evidence = background_evidence(thumbnails.images, masks, c2ws, intrinsics)
    if evidence is None:
        return "direction", "no two views share background directions: nothing says it is near"
    return ("volume" if evidence.kind == "near" else "direction"), evidence.describe()


def decide_scene_model(config: SceneModelSettings, dataset: PlantDataset) -> SceneModel:
    """The plant box (masks' visual hull, else SfM points, as ``plant_box_source`` says), the pixel footprint
    at it, the masks / alpha flags and the usable SfM depth of the training ``dataset``; logged once."""
    source = config.plant_box_source
    scene_aabb = dataset.scene_box.aabb.float().cpu()
    thumbnails = _Thumbnails(_evenly_spaced(len(dataset), BACKGROUND_VIEWS), [], [], [])
    hull_inputs = _hull_masks(dataset, config.hull_resolution, thumbnails)
    box: Optional[Tensor] = None
    chosen = "none"
    reasons: List[str] = []
    if source in ("auto", "masks"):
        if hull_inputs is None:
            reasons.append("no masks (no mask_path, no alpha channel)")
            if source == "masks":
                raise InputError(
                    "plant_box_source=masks but the scene has no masks (no mask_path, no alpha channel)",
                    path=config.data,
                    fix="give masks (mask_path per frame, or RGBA images) that match the poses, or use plant_box_source auto",
                )
        else:
            box, why = _hull_box(dataset, *hull_inputs, config.hull_resolution, config.hull_min_view_fraction)
            reasons.append(why)
            if box is None:  # masks that exist but carve nothing do not match the cameras
                raise _masks_disagree(config, why)
            chosen = "masks"
    if box is None and source in ("auto", "sfm"):
        box, why = _sfm_box(dataset)
        reasons.append(why)
        chosen = "sfm" if box is not None else "none"
        if source == "sfm" and box is None:
            raise InputError(f"plant_box_source=sfm but {why}", path=config.data)
    if source == "none":
        reasons.append("plant_box_source=none")
    if box is not None:
        box = box_math.expand_box(box, config.plant_box_margin, clip_to=scene_aabb)
        if chosen == "masks" and not bool(torch.all(box[1] > box[0])):
            raise _masks_disagree(config, "their visual hull lies outside the scene box")
    cameras = dataset.cameras
    footprint = box_math.pixel_footprint(
        cameras.camera_to_worlds[:, :3, 3].float().cpu(),
        cameras.fx[:, 0].float().cpu(),
        (box if box is not None else scene_aabb).mean(dim=0),
    )
    depth_count, depth_reason = _sfm_depth_observations(config, dataset, box)
    has_alpha = len(dataset) > 0 and dataset.get_numpy_image(0).shape[-1] == 4
    background, background_reason = _decide_background(dataset, thumbnails, hull_inputs is not None, has_alpha, box)
    scene_model = SceneModel(
        plant_box=None if box is None else (tuple(box[0].tolist()), tuple(box[1].tolist())),  # type: ignore[arg-type]
        plant_box_source=chosen,
        reason="; ".join(reasons),
        has_masks=hull_inputs is not None,
        has_alpha=has_alpha,
        pixel_footprint=footprint,
        sfm_depth_observations=depth_count,
        background=background,
        background_reason=background_reason,
    )
    CONSOLE.log(f"{scene_model.describe()}; SfM depth: {depth_reason}")
    return scene_model
