"""Is the background far (a function of the ray direction) or near (3D, with parallax)? Decided from the images.

A direction-only background assumes that every camera sees the same colour along the same direction
d. That is testable on the training views themselves: for a background pixel u of view i with direction
d = R_i K_i^-1 u, the pixel of view j that looks along d is u' = K_j R_j^T d (a rotation-only warp,
the homography at infinity). Then

    e_dir   = median_u |c_i(u) - c_j(u')|               (0 up to resampling when the background is at infinity)
    e_shift = median_u |c_i(u) - c_j(u' + delta)|       (the background's texture contrast at a shift delta)
    ratio   = e_dir / e_shift

With parallax (a floor, walls, neighbouring plants a few metres away) u' lands on another point of the
scene and e_dir grows to the texture contrast, ratio -> 1; at infinity ratio -> 0. Pairs (i, j) are the
widest-baseline partners whose optical axes are within ``max_axis_angle`` (the same directions are in
view of both), plant pixels (masks, dilated) of either view are left out, and view i's colours are
multiplied by the per-channel gain that best maps them onto view j's matches (least squares,
g = sum c_i c_j / sum c_i^2), so exposure / white-balance drift between frames does not read as parallax. A background without texture (e_shift below ``flat_contrast``) needs no 3D model either.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import List, Literal, Optional, Sequence

import torch
import torch.nn.functional as F
from jaxtyping import Bool, Float
from torch import Tensor

BackgroundKind = Literal["far", "near"]

NEAR_RATIO = 0.5
"""ratio = e_dir / e_shift above which the background has parallax (near); measured values in the tests."""
FLAT_CONTRAST = 0.01
"""e_shift (colour units 0..1) below which the background is too flat to need (or show) any parallax."""


@dataclass(frozen=True)
class BackgroundEvidence:
    """What the direction-consistency test measured, and what it decided."""

    kind: BackgroundKind
    ratio: float
    direction_error: float
    shift_error: float
    pairs: int
    pixels: int

    def describe(self) -> str:
        return (
            f"{'near (3D, parallax)' if self.kind == 'near' else 'far (direction-only)'}: background colour along the "
            f"same direction differs {self.direction_error:.3f} between {self.pairs} view pairs vs texture contrast "
            f"{self.shift_error:.3f} (ratio {self.ratio:.2f}, near above {NEAR_RATIO}; {self.pixels} pixels)"
        )


def camera_directions(
    c2w: Float[Tensor, "3 4"], intrinsics: Float[Tensor, "4"], pixels: Float[Tensor, "n 2"]
) -> Float[Tensor, "n 3"]:
    """World directions of continuous pixel positions (x, y) (pixel i's centre is i + 0.5), OpenGL camera axes."""
    fx, fy, cx, cy = intrinsics.tolist()
    local = torch.stack([(pixels[:, 0] - cx) / fx, -(pixels[:, 1] - cy) / fy, -torch.ones_like(pixels[:, 0])], dim=-1)
    return local @ c2w[:3, :3].T


def project_directions(
    c2w: Float[Tensor, "3 4"], intrinsics: Float[Tensor, "4"], directions: Float[Tensor, "n 3"]
) -> tuple[Float[Tensor, "n 2"], Bool[Tensor, "n"]]:
    """Continuous pixel positions where a camera at infinity sees ``directions``, and which lie in front of it."""
    fx, fy, cx, cy = intrinsics.tolist()
    local = directions @ c2w[:3, :3]
    depth = -local[:, 2]
    in_front = depth > 1e-6
    safe = torch.where(in_front, depth, torch.ones_like(depth))
    pixels = torch.stack([fx * local[:, 0] / safe + cx, -fy * local[:, 1] / safe + cy], dim=-1)
    return pixels, in_front


def _sample(image: Float[Tensor, "h w c"], pixels: Float[Tensor, "n 2"]) -> Float[Tensor, "n c"]:
    """Bilinear colours at continuous pixel positions (align_corners=False: pixel i spans [i, i + 1))."""
    height, width = image.shape[:2]
    grid = torch.stack([2 * pixels[:, 0] / width - 1, 2 * pixels[:, 1] / height - 1], dim=-1)
    sampled = F.grid_sample(image.permute(2, 0, 1)[None], grid[None, None], mode="bilinear", align_corners=False)
    return sampled[0, :, 0].T


def _inside(pixels: Float[Tensor, "n 2"], mask: Bool[Tensor, "h w"]) -> Bool[Tensor, "n"]:
    """In the image and on its background (mask False at the nearest pixel)."""
    height, width = mask.shape
    inside = (pixels[:, 0] >= 0.5) & (pixels[:, 0] < width - 0.5) & (pixels[:, 1] >= 0.5) & (pixels[:, 1] < height - 0.5)
    columns = pixels[:, 0].long().clamp(0, width - 1)
    rows = pixels[:, 1].long().clamp(0, height - 1)
    return inside & ~mask[rows, columns]


def _partner(index: int, c2ws: Float[Tensor, "v 3 4"], max_axis_angle: float) -> Optional[int]:
    """The view with the widest baseline to ``index`` whose optical axis is within ``max_axis_angle`` degrees."""
    axes = -c2ws[:, :3, 2]
    cosines = axes @ axes[index]
    baselines = torch.linalg.norm(c2ws[:, :3, 3] - c2ws[index, :3, 3], dim=-1)
    candidates = (cosines > math.cos(math.radians(max_axis_angle))) & (baselines > 1e-6)
    candidates[index] = False
    if not bool(candidates.any()):
        return None
    return int(torch.where(candidates, baselines, torch.full_like(baselines, -1.0)).argmax())


def background_evidence(
    images: Sequence[Float[Tensor, "h w 3"]],
    masks: Sequence[Bool[Tensor, "h w"]],
    c2ws: Float[Tensor, "v 3 4"],
    intrinsics: Float[Tensor, "v 4"],
    max_axis_angle: float = 30.0,
    pixels_per_view: int = 3000,
    seed: int = 0,
) -> Optional[BackgroundEvidence]:
    """The direction-consistency test of the module docstring on a few views (images in 0..1, masks = plant,
    already dilated by the caller); None when no pair of views shares directions or no background is left."""
    generator = torch.Generator().manual_seed(seed)
    direction_errors: List[Tensor] = []
    shift_errors: List[Tensor] = []
    pairs = 0
    for i in range(len(images)):
        j = _partner(i, c2ws, max_axis_angle)
        if j is None:
            continue
        height, width = masks[i].shape
        rows, columns = torch.nonzero(~masks[i], as_tuple=True)
        if len(rows) == 0:
            continue
        chosen = torch.randperm(len(rows), generator=generator)[:pixels_per_view]
        pixels = torch.stack([columns[chosen], rows[chosen]], dim=-1).float() + 0.5
        warped, in_front = project_directions(c2ws[j], intrinsics[j], camera_directions(c2ws[i], intrinsics[i], pixels))
        angle = torch.rand(len(pixels), generator=generator) * 2 * math.pi
        shift = 0.05 * max(height, width) * torch.stack([torch.cos(angle), torch.sin(angle)], dim=-1)
        valid = in_front & _inside(warped, masks[j]) & _inside(warped + shift, masks[j])
        if int(valid.sum()) < 50:
            continue
        colours = images[i][rows[chosen][valid], columns[chosen][valid]]
        matches = _sample(images[j], warped[valid])
        gain = (colours * matches).sum(dim=0) / (colours * colours).sum(dim=0).clamp_min(1e-8)
        colours = colours * gain
        direction_errors.append((colours - matches).abs().mean(dim=-1))
        shift_errors.append((colours - _sample(images[j], warped[valid] + shift[valid])).abs().mean(dim=-1))
        pairs += 1
    if not direction_errors:
        return None
    direction_error = float(torch.cat(direction_errors).median())
    shift_error = float(torch.cat(shift_errors).median())
    ratio = direction_error / max(shift_error, 1e-6)
    near = shift_error >= FLAT_CONTRAST and ratio > NEAR_RATIO
    return BackgroundEvidence(
        kind="near" if near else "far",
        ratio=ratio,
        direction_error=direction_error,
        shift_error=shift_error,
        pairs=pairs,
        pixels=int(sum(len(errors) for errors in direction_errors)),
    )


def dilate(mask: Bool[Tensor, "h w"], pixels: int) -> Bool[Tensor, "h w"]:
    """Grow the plant by ``pixels`` (a (2p+1)^2 max filter): its soft edge is not background."""
    if pixels <= 0:
        return mask
    grown = F.max_pool2d(mask.float()[None, None], kernel_size=2 * pixels + 1, stride=1, padding=pixels)
    return grown[0, 0] > 0.5
