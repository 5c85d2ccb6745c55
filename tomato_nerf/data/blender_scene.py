"""Turn a NeRF-synthetic (Blender) scene into a nerfstudio-data scene at a chosen resolution.

nerfstudio's ``blender-data`` parser has no image downscaling, but the citrus study and our benchmarks
train lego at 100 and 200 px. This writes ``transforms.json`` (fl = 0.5 W / tan(camera_angle_x / 2),
principal point at the centre) with the official train/val/test split as ``*_filenames`` and RGBA
images resized with an area filter (premultiplied, so edges do not bleed the background colour).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np
from PIL import Image

from tomato_nerf.errors import InputError
from tomato_nerf.staging import staged_dir

SPLITS = ("train", "val", "test")


def _resize_rgba(image: Image.Image, size: int) -> Image.Image:
    """Area-filtered resize of an RGBA image with premultiplied alpha."""
    rgba = np.asarray(image.convert("RGBA"), dtype=np.float32) / 255.0
    premultiplied = np.concatenate([rgba[..., :3] * rgba[..., 3:], rgba[..., 3:]], axis=-1)
    channels = [
        np.asarray(Image.fromarray(premultiplied[..., c]).resize((size, size), Image.BOX)) for c in range(4)
    ]
    out = np.stack(channels, axis=-1)
    alpha = out[..., 3:]
    rgb = np.where(alpha > 1e-6, out[..., :3] / np.maximum(alpha, 1e-6), 0.0)
    return Image.fromarray((np.concatenate([rgb, alpha], -1).clip(0, 1) * 255 + 0.5).astype(np.uint8), "RGBA")


def blender_to_nerfstudio(
    blender_dir: Path, output_dir: Path, resolution: int, max_frames: Optional[Dict[str, int]] = None
) -> Path:
    """Write a nerfstudio-data copy of ``blender_dir`` at ``resolution`` px; returns ``output_dir``.

    Args:
        max_frames: optional cap per split (e.g. {"test": 25}), keeping frames evenly spaced.
    """
    blender_dir, output_dir = Path(blender_dir), Path(output_dir)
    frames: List[dict] = []
    split_names: Dict[str, List[str]] = {}
    fov_x: Optional[float] = None
    with staged_dir(output_dir) as staging:
        (staging / "images").mkdir()
        for split in SPLITS:
            meta_path = blender_dir / f"transforms_{split}.json"
            if not meta_path.exists():
                raise InputError("missing", path=meta_path, fix="a Blender scene has transforms_{train,val,test}.json")
            meta = json.loads(meta_path.read_text())
            fov_x = float(meta["camera_angle_x"])
            split_frames = meta["frames"]
            cap = (max_frames or {}).get(split)
            if cap is not None and cap < len(split_frames):
                split_frames = [split_frames[int(i)] for i in np.linspace(0, len(split_frames) - 1, cap).round()]
            split_names[split] = []
            for frame in split_frames:
                source = blender_dir / (frame["file_path"].removeprefix("./") + ".png")
                if not source.exists():
                    raise InputError("image listed in the transforms is missing", path=source)
                name = f"images/{split}_{source.stem}.png"
                _resize_rgba(Image.open(source), resolution).save(staging / name)
                frames.append({"file_path": name, "transform_matrix": frame["transform_matrix"]})
                split_names[split].append(name)
        assert fov_x is not None
        focal = 0.5 * resolution / math.tan(0.5 * fov_x)
        transforms = {
            "camera_model": "OPENCV",
            "fl_x": focal,
            "fl_y": focal,
            "cx": resolution / 2.0,
            "cy": resolution / 2.0,
            "w": resolution,
            "h": resolution,
            "frames": frames,
            "train_filenames": split_names["train"],
            "val_filenames": split_names["val"],
            "test_filenames": split_names["test"],
        }
        (staging / "transforms.json").write_text(json.dumps(transforms, indent=1))
    return output_dir
