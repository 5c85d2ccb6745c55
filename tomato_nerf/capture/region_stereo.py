"""Is the surface a pixel sees inside the target region or behind it? Two-range plane-sweep stereo.

For a pixel of a reference view with ray x(t) = o + t d and in-region interval [t0, t1]
(:meth:`tomato_nerf.capture.target_region.TargetRegion.ray_interval`), depth hypotheses are taken
in two ranges: *inside*, t_k = t0 + (t1 - t0)(k + 1/2)/K, and *beyond*, uniform in inverse depth
from t1 to ``far`` orbit radii. Each hypothesis is projected into the ``sources`` views nearest in
viewing direction; the photo-consistency cost of source s is one minus the zero-mean normalised
cross-correlation over a ``window`` x ``window`` box of grey levels,

    C_s(x, t) = 1 - cov(I, S_t) / sqrt(var(I) var(S_t)),

(invariant to a view's exposure gain and offset), and the pixel's cost at t is the mean of the
``best_of`` lowest C_s (a source that does not see the point is outvoted). The pixel's score

    score(x) = min_{t beyond} C(x, t) - min_{t inside} C(x, t)

is positive when the surface it sees lies inside the region (the plant), negative when it lies
behind (floor, walls, the neighbours in the row). The ray's hit with the ground plane is one more
'beyond' hypothesis: the floor right under the plant is tested at its exact depth. Textureless pixels (grey std under ``min_std``)
get no score: stereo cannot tell and the colour refinement decides.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from jaxtyping import Float

from tomato_nerf.capture.target_region import TargetRegion


@dataclass
class RegionStereoOptions:
    """Settings of the two-range sweep."""

    size: int = 128
    """Long side (px) of the images the sweep runs on (scores are upsampled to the frame)."""
    sources: int = 4
    """Source views per reference view: the nearest in viewing direction beyond ``min_angle_deg``."""
    min_angle_deg: float = 3.0
    best_of: int = 2
    inside_depths: int = 24
    beyond_depths: int = 24
    far: float = 30.0
    """Farthest 'beyond' hypothesis, in orbit radii."""
    window: int = 5
    min_std: float = 0.015
    """Reference pixels whose window's grey std is below this have no score (NaN)."""


@dataclass
class StereoView:
    """One registered view for the sweep: grey image at sweep size and its pose."""

    name: str
    grey: Float[torch.Tensor, "h w"]
    camera: object  # pycolmap.Camera of the full-resolution frame
    rotation: Float[np.ndarray, "3 3"]  # cam_from_world
    translation: Float[np.ndarray, "3"]
    scale: float  # full-resolution px per sweep px

    @property
    def centre(self) -> np.ndarray:
        return -self.rotation.T @ self.translation

    @property
    def forward(self) -> np.ndarray:
        return self.rotation[2]


def grey_at(image: Float[np.ndarray, "H W 3"], size: int) -> Float[torch.Tensor, "h w"]:
    """Luminance (Rec. 601) of an RGB image in [0, 1], area-downscaled so the long side is <= ``size``."""
    tensor = torch.from_numpy(np.ascontiguousarray(image[..., :3], dtype=np.float32)).permute(2, 0, 1)[None]
    grey = (tensor * torch.tensor([0.299, 0.587, 0.114]).view(1, 3, 1, 1)).sum(1, keepdim=True)
    factor = max(1, int(np.ceil(max(image.shape[:2]) / size)))
    if factor > 1:
        grey = F.avg_pool2d(grey, factor, ceil_mode=True)
    return grey[0, 0]


def pick_sources(views: Sequence[StereoView], index: int, options: RegionStereoOptions) -> List[int]:
    """The ``sources`` views whose optical axes are nearest to view ``index``'s, at least ``min_angle_deg`` away."""
    forwards = np.array([v.forward for v in views])
    angles = np.degrees(np.arccos(np.clip(forwards @ forwards[index], -1.0, 1.0)))
    order = [j for j in np.argsort(angles) if j != index and angles[j] >= options.min_angle_deg]
    return order[: options.sources]


def _box_mean(x: torch.Tensor, window: int) -> torch.Tensor:
    return F.avg_pool2d(x, window, stride=1, padding=window // 2, count_include_pad=False)


def _pixel_rays(view: StereoView) -> tuple:
    h, w = view.grey.shape
    jj, ii = np.meshgrid(np.arange(w), np.arange(h))
    uv = np.stack([(jj.ravel() + 0.5) * view.scale, (ii.ravel() + 0.5) * view.scale], axis=1)
    normalised = view.camera.cam_from_img(uv)
    directions = np.concatenate([normalised, np.ones((len(uv), 1))], axis=1) @ view.rotation  # R^T x, row form
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    return np.broadcast_to(view.centre, directions.shape), directions


def _sample(source: StereoView, points: Float[np.ndarray, "n 3"]) -> torch.Tensor:
    """Grey level of ``source`` at the projections of ``points`` (NaN when behind it or outside the frame)."""
    in_camera = points @ source.rotation.T + source.translation
    front = in_camera[:, 2] > 1e-6
    uv = np.full((len(points), 2), -10.0)
    if front.any():
        uv[front] = source.camera.img_from_cam(in_camera[front])
    h, w = source.grey.shape
    grid = torch.from_numpy(np.stack([uv[:, 0] / source.scale / w * 2 - 1, uv[:, 1] / source.scale / h * 2 - 1], axis=1))
    values = F.grid_sample(
        source.grey[None, None], grid.float().view(1, 1, -1, 2), mode="bilinear", align_corners=False, padding_mode="zeros"
    ).view(-1)
    outside = (grid.abs() > 1).any(dim=1) | torch.from_numpy(~front)
    return values.masked_fill(outside, float("nan"))


def _window_cost(reference: torch.Tensor, warped: Float[torch.Tensor, "k h w"], window: int) -> torch.Tensor:
    """1 - ZNCC per hypothesis over the window (NaN where a source pixel in the window is missing)."""
    ref = reference[None].expand_as(warped)
    missing = torch.isnan(warped)
    warped = warped.nan_to_num(0.0)
    stack = torch.stack([warped, warped * warped, warped * ref, missing.float()], dim=1)  # k 4 h w
    means = _box_mean(stack.flatten(0, 1)[:, None], window).view(stack.shape)
    mean_ref = _box_mean(reference[None, None], window)[0, 0]
    var_ref = _box_mean((reference * reference)[None, None], window)[0, 0] - mean_ref**2
    mean_s, var_s = means[:, 0], means[:, 1] - means[:, 0] ** 2
    covariance = means[:, 2] - mean_s * mean_ref
    ncc = covariance / torch.sqrt(torch.clamp(var_ref * var_s, min=1e-10))
    cost = 1.0 - ncc.clamp(-1.0, 1.0)
    return cost.masked_fill(means[:, 3] > 0, float("nan"))


def region_scores(
    views: Sequence[StereoView], region: TargetRegion, index: int, options: Optional[RegionStereoOptions] = None
) -> tuple:
    """(score, hits) of view ``index`` at sweep size: score as in the module docstring (NaN: no decision),
    hits = the pixel's ray crosses the region."""
    options = options or RegionStereoOptions()
    view = views[index]
    h, w = view.grey.shape
    origins, directions = _pixel_rays(view)
    t0, t1 = region.ray_interval(origins, directions)
    hits = t1 > t0
    t0 = np.where(hits, t0, 1.0)
    t1 = np.where(hits, t1, 1.0 + 1e-3)
    inside = (np.arange(options.inside_depths) + 0.5) / options.inside_depths
    beyond = (np.arange(options.beyond_depths) + 0.5) / options.beyond_depths
    far = options.far * region.orbit_radius
    t_inside = t0[None] + (t1 - t0)[None] * inside[:, None]
    inverse = 1.0 / t1[None] + (1.0 / far - 1.0 / t1[None]) * beyond[:, None]
    t_ground = region.ground_distance(origins, directions)
    t_ground = np.where(np.isfinite(t_ground) & (t_ground > t1), t_ground, far)  # the floor, tested exactly
    depths = np.concatenate([t_inside, 1.0 / np.maximum(inverse, 1e-12), t_ground[None]], axis=0)  # (K, h*w)
    points = origins[None] + depths[..., None] * directions[None]
    costs = []
    for source_index in pick_sources(views, index, options):
        warped = _sample(views[source_index], points.reshape(-1, 3)).view(len(depths), h, w)
        costs.append(_window_cost(view.grey, warped, options.window))
    if not costs:
        return np.full((h, w), np.nan, dtype=np.float32), hits.reshape(h, w)
    stacked = torch.stack(costs)  # s k h w
    best = torch.sort(stacked.nan_to_num(2.0), dim=0).values[: options.best_of].mean(0)
    k_in = options.inside_depths
    score = best[k_in:].min(0).values - best[:k_in].min(0).values
    mean_ref = _box_mean(view.grey[None, None], options.window)[0, 0]
    std_ref = torch.sqrt(torch.clamp(_box_mean((view.grey**2)[None, None], options.window)[0, 0] - mean_ref**2, min=0))
    score = score.masked_fill(std_ref < options.min_std, float("nan"))
    return score.numpy(), hits.reshape(h, w)

