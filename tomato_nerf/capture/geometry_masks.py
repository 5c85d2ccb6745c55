"""Target masks from the capture's geometry first: what the cameras orbit, seen in front of what lies behind it.

1. Region (:mod:`tomato_nerf.capture.target_region`): the box the cameras orbit, standing on the ground.
2. Stereo (:mod:`tomato_nerf.capture.region_stereo`): per pixel whose ray crosses the box, is the surface it
   sees inside the box (score > 0) or behind it (score < 0)? Pixels whose ray misses the box are background.
3. Colour, trained by geometry: pixels with score > ``plant_score`` are plant samples, pixels with score <
   ``background_score`` or off the box are background samples (``samples_per_view`` of each per view, CIE Lab);
   a k-NN vote (:class:`tomato_nerf.capture.sfm_masks.ColourVote`) labels every pixel inside the box's
   image. The vote is fitted twice: stereo's plant samples hold a halo of wall and floor around leaves and
   fruit (its windows straddle their edges), so the second fit keeps only the plant samples the first vote
   agrees with (``plant_sample_agreement``). Neighbour plants of the same colours never enter the plant
   samples: stereo puts them behind the box.
4. Hull: a voxel of the box (``hull_resolution`` per side) is occupied when it projects inside the vote's masks
   (step 3, before step 5) of at least ``hull_agreement`` of the views that see it; each frame's mask keeps only
   what lies within ``hull_dilation`` px of the occupied voxels' silhouette. The floor, the walls and the
   neighbours seen behind the box are the target's colours in one view but a different place in the next, so the
   space they would fill is carved; the plant is where every view puts it. A neighbour standing inside the box
   is where every view puts it too: the hull's voxels that grow from another base than the one on the orbit's
   axis are the neighbour's (:mod:`tomato_nerf.capture.plant_parts`), off the masks, and hide the target where
   they stand in front of it.
   The hull also tells which views something in front of the plant covers (a neighbour's leaf before the lens:
   :mod:`tomato_nerf.capture.occluded_views`); they are left out of the scene.
5. Parts: specks under ``speck_fraction`` of the image are dropped. Without the hull, so are connected parts of
   the mask whose mean stereo score is below ``min_component_score`` (stereo puts them behind the box: a
   neighbour's pot of the target's colours) -- except the part holding the most stereo-sure plant pixels, which
   is the plant even when floor joins it. The vote's own edge refinement
   (:func:`tomato_nerf.capture.masks.refine_edges`) places the edges; no GrabCut after the vote: its per-frame
   colour models drop whole leaves seen against the wall.

The score of each mask's agreement with the others is :func:`tomato_nerf.capture.hull_checks.multiview_consistency`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable, Dict, List, Optional, Sequence

import cv2
import numpy as np
import tyro
import torch  # noqa: F401  (before pycolmap: pycolmap first, then torch, breaks PIL's PNG writer)
from jaxtyping import Bool, Float
from skimage import measure, morphology

from tomato_nerf.capture.frames import unit_rgb
from tomato_nerf.capture.occluded_views import OccludedViewOptions, occluded_views, view_agreement
from tomato_nerf.capture.plant_parts import BaseOptions, target_voxels
from tomato_nerf.capture.region_stereo import RegionStereoOptions, StereoView, grey_at, region_scores
from tomato_nerf.capture.sfm_masks import (
    ColourVote, SfmMaskOptions, camera_depth, nearest_depth, project_to_pixels, rgb_to_lab,
)
from tomato_nerf.capture.target_region import TargetRegion, TargetRegionOptions, find_target_region
from tomato_nerf.progress import progress_bar


MASK_HOLE_FRACTION = 0.0001
"""Holes of the geometry masks smaller than this fraction of the frame are filled (6 px at 256 x 256: specular
spots; the sfm-colour masks fill up to 0.0005). Larger fills close the true gaps between leaflets, where the wall
or a neighbour shows through; 0 lets a glint on a leaf punch a hole through it."""


@dataclass
class GeometryMaskOptions:
    """Settings of the geometry-first masks (see the module docstring)."""

    plant_radius: float = 0.55
    """How far the plant may reach from the orbit's axis, as a fraction of the cameras' distance from it
    (raise it when the camera circled close around a wide plant)."""
    plant_score: float = 0.3
    """Stereo score above which a pixel is a plant sample of the colour vote."""
    background_score: float = -0.05
    """Stereo score below which a pixel is a background sample."""
    min_component_score: float = 0.05
    """Without the hull (``hull_agreement`` 0), connected parts of a mask whose mean stereo score is below this are
    dropped (a neighbour's pot of the target's colours, seen beside it). With the hull they are not: it removes what
    lies behind the box, and the parts' mean score would also drop the plant's upper leaves seen against a
    compressed wall."""
    speck_fraction: float = 0.0005
    """Connected parts smaller than this fraction of the image are dropped (glass panes' glints of leaf colour)."""
    samples_per_view: int = 1000
    hull_agreement: float = 0.8
    """A voxel of the box is the target's when this share of the views that see it have it inside their colour
    vote's mask (0: no hull). Lower keeps more of the floor and neighbours some views mistake for the plant; higher
    carves thin leaves. Cost: the vote is run once more per frame and ``hull_resolution``^3 voxels are projected
    into every view (measured: benchmarks/results/notes.md, 'Option measurements')."""
    hull_resolution: int = 128
    """Voxels per side of the box."""
    hull_dilation: int = 1
    """The hull's silhouette is closed by 3 px and grown by this many px (at a grid of at most
    ``HULL_GRID`` px on the long side) before it cuts the mask: voxels are coarser than leaf edges. Grown more, it
    keeps what is seen through the gaps between the target's leaves (a neighbour straight behind, the wall)."""
    plant_sample_agreement: float = 0.8
    """The vote is fitted twice: the second time a plant sample is kept only where the first vote's plant fraction
    is at least this (0: one fit). Stereo's plant samples include a halo of wall and floor around leaves and fruit
    (its windows straddle their edges), which makes wall colours a coin toss; lower keeps more of that halo. The
    cost: lit top leaves the first vote doubts can be lost."""
    split_neighbours: bool = True
    """Keep only the hull's voxels that grow from the base on the orbit's axis (:mod:`tomato_nerf.capture.plant_parts`):
    a neighbour standing inside the box is not the target, and hides it where it stands in front."""
    bases: tyro.conf.Suppress[BaseOptions] = field(default_factory=BaseOptions)
    occluded: tyro.conf.Suppress[OccludedViewOptions] = field(default_factory=OccludedViewOptions)
    """When a view's colours on the hull say something in front of the camera covers the plant
    (:mod:`tomato_nerf.capture.occluded_views`; with the hull only)."""
    region: tyro.conf.Suppress[TargetRegionOptions] = field(default_factory=TargetRegionOptions)
    stereo: tyro.conf.Suppress[RegionStereoOptions] = field(default_factory=RegionStereoOptions)
    colour: tyro.conf.Suppress[SfmMaskOptions] = field(default_factory=lambda: SfmMaskOptions(hole_fraction=MASK_HOLE_FRACTION))
    """k of the colour vote, edge refinement and hole filling."""

    def region_options(self) -> TargetRegionOptions:
        return replace(self.region, inner_radius=self.plant_radius)


@dataclass
class ViewEvidence:
    """Stereo evidence of one view at the sweep's size (a few kB per view, whatever the frame size)."""

    score: Float[np.ndarray, "h w"]
    """0 where stereo has no decision."""
    hits: Bool[np.ndarray, "h w"]

    def at(self, height: int, width: int) -> tuple:
        """(score, hits) resized to a frame of ``height x width`` (bilinear / nearest)."""
        score = cv2.resize(self.score, (width, height), interpolation=cv2.INTER_LINEAR)
        hits = cv2.resize(self.hits.astype(np.uint8), (width, height), interpolation=cv2.INTER_NEAREST) > 0
        return score, hits


class GeometryMasker:
    """Masks of one capture; build with :meth:`fit`."""

    def __init__(self, region: TargetRegion, evidence: Dict[str, ViewEvidence], vote: ColourVote, options: GeometryMaskOptions,
                 hull: Optional["TargetHull"] = None):
        self.region = region
        self.evidence = evidence
        self.vote = vote
        self.options = options
        self.hull = hull
        self.occluded: Dict[str, float] = {}
        """{frame: its colour agreement over the median's} of the views something in front of the plant covers
        (:func:`tomato_nerf.capture.occluded_views.occluded_views`): no mask of theirs holds the plant as it is."""

    @classmethod
    def fit(
        cls,
        reconstruction,
        names: Sequence[str],
        load: Callable[[str], np.ndarray],
        options: Optional[GeometryMaskOptions] = None,
        region: Optional[TargetRegion] = None,
    ) -> Optional["GeometryMasker"]:
        """None when the capture is no orbit of a subject, or stereo labels too few samples of either class.
        ``region``: the capture's :func:`~tomato_nerf.capture.target_region.find_target_region`, when already found."""
        options = options or GeometryMaskOptions()
        region = region or find_target_region(reconstruction, options.region_options())
        if region is None:
            return None
        images = {image.name: image for image in reconstruction.images.values() if image.has_pose}
        names = [name for name in names if name in images]
        views = [_stereo_view(images[name], unit_rgb(load(name)), options.stereo.size) for name in names]
        evidence: Dict[str, ViewEvidence] = {}
        with progress_bar() as progress:
            for index in progress.track(range(len(views)), description="Stereo: plant in front of its surroundings"):
                score, hits = region_scores(views, region, index, options.stereo)
                evidence[names[index]] = ViewEvidence(score=np.nan_to_num(score, nan=0.0).astype(np.float32), hits=hits)
        vote = ColourVote.fit(*_colour_samples(names, load, evidence, options), options.colour)
        if vote is not None and options.plant_sample_agreement > 0:
            vote = ColourVote.fit(*_colour_samples(names, load, evidence, options, vote), options.colour)
        if vote is None:
            return None
        masker = cls(region, evidence, vote, options)
        if options.hull_agreement > 0:
            masker.hull = TargetHull.carve(region, [images[name] for name in names],
                                           (masker.voted(name, load(name)) for name in names), options)
            agreement = view_agreement(masker.hull.voxels, masker.hull.cell, masker.hull.images, names, load,
                                       options.occluded)
            masker.occluded = occluded_views(agreement, options.occluded)
        return masker

    def voted(self, name: str, image: np.ndarray) -> Bool[np.ndarray, "h w"]:
        """Step 3: the colour vote's mask of the frame, inside the box's image."""
        image = unit_rgb(image)
        return self.vote.mask(image) & self.evidence[name].at(*image.shape[:2])[1]

    def mask(self, name: str, image: np.ndarray) -> Bool[np.ndarray, "h w"]:
        """The target's mask of the frame ``name`` (see the module docstring, steps 3-5)."""
        image = unit_rgb(image)
        mask = self.voted(name, image)
        if self.hull is not None:
            mask &= self.hull.silhouette(name, mask.shape)
        else:
            score, _ = self.evidence[name].at(*image.shape[:2])
            mask = drop_components_behind(mask, score, self.options.min_component_score, self.options.plant_score)
        mask = morphology.remove_small_objects(mask, max_size=int(self.options.speck_fraction * mask.size))
        return morphology.remove_small_holes(mask, max_size=int(self.options.colour.hole_fraction * mask.size) + 1)


HULL_GRID = 256
"""Long side (px) of the grid the hull is carved and drawn on (frames larger than this are read every k-th pixel)."""


@dataclass
class TargetHull:
    """The occupied voxels of the target box (:meth:`carve`, step 4 of the module docstring)."""

    voxels: Float[np.ndarray, "m 3"]
    """World centres of the target's occupied voxels."""
    images: Dict[str, object]
    """The pycolmap images, by frame name."""
    dilation: int
    others: Float[np.ndarray, "k 3"] = field(default_factory=lambda: np.zeros((0, 3), dtype=np.float32))
    """World centres of the occupied voxels that are a neighbour's (they hide the target where they stand in front)."""
    cell: float = 0.0
    """A voxel's longest edge (SfM units)."""

    @classmethod
    def carve(cls, region: TargetRegion, images: Sequence, masks, options: GeometryMaskOptions) -> "TargetHull":
        """Keep a voxel seen by >= 3 views when >= ``hull_agreement`` of them have it inside their mask (``masks``:
        one per image, in order; read one at a time); the kept voxels that grow from another base than the one on
        the orbit's axis are a neighbour's (:func:`tomato_nerf.capture.plant_parts.target_voxels`)."""
        n = options.hull_resolution
        cell = (region.box_max - region.box_min) / n
        axes = [region.box_min[k] + cell[k] * (np.arange(n) + 0.5) for k in range(3)]
        world = region.origin + np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3) @ region.frame
        inside = np.zeros(len(world), dtype=np.int32)
        seen = np.zeros(len(world), dtype=np.int32)
        with progress_bar() as progress:
            for image, mask in progress.track(list(zip(images, masks)), description="Carving the target's hull"):
                grid, step = _hull_grid(mask)
                rows, cols, visible = project_to_pixels(image, world, grid.shape, step)
                inside[visible] += grid[rows[visible], cols[visible]]
                seen += visible
        kept = ((seen >= 3) & (inside >= options.hull_agreement * seen)).reshape(n, n, n)
        target = kept
        if options.split_neighbours:
            axis_cell = -region.box_min[:2] / cell[:2] - 0.5
            target = target_voxels(kept, cell, axis_cell, region.orbit_radius, options.bases)
        target, other = target.ravel(), (kept & ~target).ravel()
        return cls(world[target].astype(np.float32), {image.name: image for image in images}, options.hull_dilation,
                   world[other].astype(np.float32), float(cell.max()))

    def silhouette(self, name: str, shape: tuple) -> Bool[np.ndarray, "h w"]:
        """The occupied voxels seen from frame ``name`` (``shape``: its size), closed by 3 px and grown by
        ``dilation`` px on the hull grid, less where a neighbour's voxels (:attr:`others`) stand more than two voxels
        in front of the target's: the mask holds the plant as the view sees it."""
        grid, step = _hull_grid(np.zeros(shape, dtype=bool))
        image = self.images[name]
        voxels = self.voxels.astype(np.float64)
        rows, cols, visible = project_to_pixels(image, voxels, grid.shape, step)
        drawn = np.zeros(grid.shape, dtype=np.uint8)
        drawn[rows[visible], cols[visible]] = 1
        drawn = cv2.morphologyEx(drawn, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
        if self.dilation:
            drawn = cv2.dilate(drawn, np.ones((2 * self.dilation + 1,) * 2, np.uint8))
        seen = drawn > 0
        if len(self.others):
            others = self.others.astype(np.float64)
            target = nearest_depth((rows, cols, visible), camera_depth(image, voxels), grid.shape, 2 * self.dilation + 3)
            other = nearest_depth(project_to_pixels(image, others, grid.shape, step), camera_depth(image, others),
                                  grid.shape, 3)
            seen &= ~(other + 2.0 * self.cell < target)
        return cv2.resize(seen.astype(np.uint8), (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST) > 0


def _hull_grid(mask: Bool[np.ndarray, "h w"]) -> tuple:
    """(``mask`` read every ``step``-th pixel so its long side is <= ``HULL_GRID``, ``step``)."""
    step = max(1, int(np.ceil(max(mask.shape) / HULL_GRID)))
    return mask[::step, ::step], step


def drop_components_behind(
    mask: Bool[np.ndarray, "h w"], score: Float[np.ndarray, "h w"], threshold: float, sure: float = 0.3
) -> Bool[np.ndarray, "h w"]:
    """The mask without its 8-connected components whose mean ``score`` is below ``threshold``; the component
    holding the most pixels stereo is ``sure`` of (score > sure) is always kept (the plant, with some floor)."""
    labels = measure.label(mask, connectivity=2)
    if labels.max() == 0:
        return mask
    counts = np.bincount(labels.ravel())
    means = np.bincount(labels.ravel(), weights=score.ravel()) / np.maximum(counts, 1)
    keep = means >= threshold
    confident = np.bincount(labels.ravel(), weights=(score > sure).ravel(), minlength=len(counts))
    confident[0] = 0
    if confident.max() > 0:
        keep[int(np.argmax(confident))] = True
    keep[0] = False
    return keep[labels]


def _stereo_view(image, frame: np.ndarray, size: int) -> StereoView:
    grey = grey_at(frame, size)
    pose = image.cam_from_world()
    return StereoView(
        name=image.name, grey=grey, camera=image.camera, rotation=pose.rotation.matrix(),
        translation=np.asarray(pose.translation), scale=frame.shape[1] / grey.shape[1],
    )


def _colour_samples(
    names: Sequence[str],
    load: Callable[[str], np.ndarray],
    evidence: Dict[str, ViewEvidence],
    options: GeometryMaskOptions,
    first_vote: Optional[ColourVote] = None,
):
    """Lab colours and labels (1 plant) of stereo-confident pixels, ``samples_per_view`` per class per view
    (frames are read again one at a time: a long video's frames never sit in memory together); with
    ``first_vote``, plant samples only where it agrees (``options.plant_sample_agreement``)."""
    rng = np.random.default_rng(0)
    colours: List[np.ndarray] = []
    labels: List[np.ndarray] = []
    for name in names:
        frame = unit_rgb(load(name))
        score, hits = evidence[name].at(*frame.shape[:2])
        plant = hits & (score > options.plant_score)
        if first_vote is not None:
            plant &= first_vote.plant_fraction(frame) >= options.plant_sample_agreement
        background = ~hits | (score < options.background_score)
        for where, label in ((plant, 1), (background, 0)):
            rows, cols = np.nonzero(where)
            pick = rng.choice(len(rows), size=min(options.samples_per_view, len(rows)), replace=False)
            colours.append(frame[rows[pick], cols[pick]])
            labels.append(np.full(len(pick), label, dtype=np.int8))
    if not colours:
        return None, None
    rgb = np.clip(np.round(np.concatenate(colours) * 255.0), 0, 255).astype(np.uint8)
    return rgb_to_lab(rgb), np.concatenate(labels)
