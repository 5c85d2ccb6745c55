"""SfM sparse depth for a depth loss (DS-NeRF style): per-frame observations -> extra rays with a target distance.

``tomato-nerf process-data`` writes, per registered frame, ``sparse_depth_path`` -> a float32 ``.npy`` of shape
(K, 4): rows ``u, v, z, error`` (see :func:`tomato_nerf.capture.scene_writing.write_sparse_depth`):

- ``u, v``: pixel coordinates in the full-resolution ``images/``, (0, 0) = top-left corner of the top-left pixel
  (nerfstudio's convention, whose ray through pixel (i, j) uses (j + 0.5, i + 0.5)). The dataparser's cameras may
  be smaller (``images_k``, ``camera_res_scale_factor``); their intrinsics are the full-res ones times
  r = fx_cam / fx_json, so the observation is at (r u, r v) in their pixel units.
- ``z``: depth along the optical axis in transforms.json units. The ray of (u, v) has the camera-frame direction
  d = ((u - cx) / fx, (v - cy) / fy, 1) (OpenCV axes; nerfstudio's OpenGL d = (x, -y, -1) has the same norm), so
  the point lies at ray distance t = z |d|. nerfstudio's dataparser maps positions p -> s (R p + T)
  (``dataparser_scale`` s, ``dataparser_transform`` [R | T]); rays through its cameras already live in that frame,
  and distances scale by s: the target is t = s z |d|. With lens distortion |d| is the norm of the *undistorted*
  direction, which ``Cameras.generate_rays`` returns as ``metadata["directions_norm"]``; that is what we use.
- ``error``: the point's mean reprojection error (px). Kept, not used as a weight: every observation counts the
  same (COLMAP's mapper already drops points with errors above 4 px).

Why not nerfstudio's ``create_sfm_depth`` + ``DepthDataset`` (depth-nerfacto's path): they store SfM depth as
16-bit millimetre PNGs at integer pixels, read with the image, so (1) the depth would ride on the pixel batch,
where a uniform draw of 4096 pixels hits only a handful of the ~0.1 % of pixels that have an observation,
while we draw observations directly, a fixed number per batch; (2) our multiscale pool downscales every image,
and a sparse depth map cannot be area-averaged; (3) integer pixels and millimetre steps round away the
sub-pixel (u, v) and the scale of a scene in arbitrary SfM units; and (4) ``DepthDataset`` falls back to a
monocular depth network downloaded at run time when a frame has no depth file, which cannot run offline.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import torch
from jaxtyping import Float, Int
from torch import Tensor

from nerfstudio.cameras.cameras import Cameras
from nerfstudio.cameras.rays import RayBundle

from tomato_nerf.errors import InputError

SPARSE_DEPTH_KEY = "sparse_depth_path"
_FIX = "re-run 'tomato-nerf process-data', or remove sparse_depth_path from transforms.json to train without SfM depth"


@dataclass
class SparseDepthObservations:
    """All SfM observations of the training images, in the dataparser's cameras' pixel units and scale."""

    image_indices: Int[Tensor, "k"]
    """Index of the training image (= camera) of each observation."""
    coords: Float[Tensor, "k 2"]
    """(y, x) = (v, u) in the camera's pixel units, nerfstudio's ``generate_rays(coords=...)`` order."""
    z_depth: Float[Tensor, "k"]
    """s z: z-depth times ``dataparser_scale``."""
    errors: Float[Tensor, "k"]
    """Reprojection error (px) of the SfM point."""
    num_files: int
    """Training frames that have a sparse depth file."""

    def __len__(self) -> int:
        return int(self.image_indices.shape[0])

    def subset(self, keep: Tensor) -> "SparseDepthObservations":
        """The observations where ``keep`` (bool [k]) is true."""
        return SparseDepthObservations(
            self.image_indices[keep], self.coords[keep], self.z_depth[keep], self.errors[keep], self.num_files
        )


def _transforms_path(data: Path) -> Path:
    return data if data.suffix == ".json" else data / "transforms.json"


def _frame_lookup(frames: List[Dict], data_dir: Path) -> Tuple[Dict[str, Dict], Dict[str, List[Dict]]]:
    """transforms.json frames by normalised image path and by file name."""
    by_path: Dict[str, Dict] = {}
    by_name: Dict[str, List[Dict]] = {}
    for frame in frames:
        file_path = Path(frame["file_path"])
        by_path[os.path.normpath(data_dir / file_path)] = frame
        by_name.setdefault(file_path.name, []).append(frame)
    return by_path, by_name


def read_sparse_depth_file(path: Path, width: Optional[float] = None, height: Optional[float] = None) -> np.ndarray:
    """One frame's (K, 4) float32 ``u, v, z, error`` rows; InputError naming the file when missing or malformed.

    ``width, height`` (full-res image size) bound u, v to [0, width] x [0, height] when given.
    """
    if not path.is_file():
        raise InputError("sparse depth file listed under sparse_depth_path does not exist", path=path, fix=_FIX)
    try:
        rows = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as error:
        raise InputError(f"not a readable .npy file ({error})", path=path, fix=_FIX) from error
    if rows.ndim != 2 or rows.shape[1] != 4 or not np.issubdtype(rows.dtype, np.number):
        raise InputError(
            f"sparse depth must be a numeric (K, 4) array of u, v, z, error rows, got {rows.dtype} {rows.shape}",
            path=path,
            fix=_FIX,
        )
    rows = rows.astype(np.float32)
    if not np.isfinite(rows).all():
        raise InputError("sparse depth holds NaN or infinite values", path=path, fix=_FIX)
    if (rows[:, 2] <= 0).any():
        behind = int((rows[:, 2] <= 0).sum())
        raise InputError(f"{behind} rows have z-depth <= 0 (behind the camera)", path=path, fix=_FIX)
    if width is not None and height is not None:
        outside = (rows[:, 0] < 0) | (rows[:, 0] > width) | (rows[:, 1] < 0) | (rows[:, 1] > height)
        if outside.any():
            raise InputError(
                f"{int(outside.sum())} rows have (u, v) outside the {width:g} x {height:g} px image "
                "(u, v must be full-resolution pixel coordinates of images/)",
                path=path,
                fix=_FIX,
            )
    return rows


def load_sparse_depth(
    data: Path, image_filenames: Sequence[Path], dataparser_scale: float, cameras: Cameras
) -> Optional[SparseDepthObservations]:
    """The sparse depth of a split's images (matched to transforms.json frames by image path, else by file name),
    converted to ``cameras``' pixel units and the dataparser's scale. None when no frame has a file.

    Args:
        data: the scene folder or its transforms.json (the dataparser's ``data``).
        image_filenames: the split's images as the dataparser lists them (image order = camera order).
        dataparser_scale: the dataparser's scale s (distances in its frame are s times transforms.json's).
        cameras: that split's cameras as the dataset holds them (after any ``camera_res_scale_factor``).
    """
    transforms = _transforms_path(Path(data))
    meta = json.loads(transforms.read_text())
    data_dir = transforms.parent
    by_path, by_name = _frame_lookup(meta.get("frames", []), data_dir)
    fx_cam = cameras.fx.view(-1).double()
    indices: List[Tensor] = []
    rows_all: List[Tensor] = []
    num_files = 0
    for index, filename in enumerate(image_filenames):
        frame = by_path.get(os.path.normpath(filename))
        if frame is None:
            candidates = by_name.get(Path(filename).name, [])
            if len(candidates) != 1:
                continue  # not ours to judge: nerfstudio matched this image; no unique frame -> no depth
            frame = candidates[0]
        if SPARSE_DEPTH_KEY not in frame:
            continue
        fx_json = frame.get("fl_x", meta.get("fl_x"))
        width, height = frame.get("w", meta.get("w")), frame.get("h", meta.get("h"))
        rows = read_sparse_depth_file(data_dir / frame[SPARSE_DEPTH_KEY], width, height)
        num_files += 1
        ratio = float(fx_cam[index]) / float(fx_json) if fx_json else 1.0
        table = torch.from_numpy(rows).double()
        table[:, :2] *= ratio
        rows_all.append(table)
        indices.append(torch.full((len(rows),), index, dtype=torch.int64))
    if num_files == 0:
        return None
    table = torch.cat(rows_all) if rows_all else torch.zeros((0, 4), dtype=torch.float64)
    return SparseDepthObservations(
        image_indices=torch.cat(indices) if indices else torch.zeros(0, dtype=torch.int64),
        coords=table[:, [1, 0]].float(),
        z_depth=(table[:, 2] * float(dataparser_scale)).float(),
        errors=table[:, 3].float(),
        num_files=num_files,
    )


class SparseDepthSampler:
    """Draws SfM observations uniformly and builds their rays (full resolution, exact sub-pixel (u, v))."""

    def __init__(
        self, observations: SparseDepthObservations, cameras: Cameras, device: Union[torch.device, str] = "cpu"
    ):
        self.observations = observations
        self.cameras = cameras.to(device)
        self.device = device

    def __len__(self) -> int:
        return len(self.observations)

    def rays(self, chosen: Int[Tensor, "m"]) -> Tuple[RayBundle, Float[Tensor, "m 1"]]:
        """Rays of the observations ``chosen`` and their target distance t = s z |d| along the unit direction."""
        obs = self.observations
        bundle = self.cameras.generate_rays(
            camera_indices=obs.image_indices[chosen].unsqueeze(-1).to(self.device),
            coords=obs.coords[chosen].to(self.device),
        )
        target = obs.z_depth[chosen].to(self.device).unsqueeze(-1) * bundle.metadata["directions_norm"]
        return bundle, target

    def sample(self, num: int, generator: Optional[torch.Generator] = None) -> Tuple[RayBundle, Float[Tensor, "m 1"]]:
        """``num`` observations drawn uniformly (with replacement): their rays and target distances."""
        chosen = torch.randint(len(self.observations), (num,), generator=generator)
        return self.rays(chosen)

    def points(self, chunk: int = 1 << 16) -> Float[Tensor, "k 3"]:
        """Every observation's 3D point in the dataparser's frame (origin + t direction), chunked."""
        out = []
        for start in range(0, len(self), chunk):
            bundle, target = self.rays(torch.arange(start, min(start + chunk, len(self))))
            out.append((bundle.origins + target * bundle.directions).cpu())
        return torch.cat(out) if out else torch.zeros((0, 3))


def inside_box(points: Float[Tensor, "k 3"], aabb: Float[Tensor, "2 3"]) -> Tensor:
    """Bool [k]: which points lie in the axis-aligned box (bounds included)."""
    return ((points >= aabb[0]) & (points <= aabb[1])).all(dim=-1)
