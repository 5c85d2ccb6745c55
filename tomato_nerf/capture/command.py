"""``tomato-nerf process-data {video,images,llff} --data IN --output-dir SCENE``.

One command from a phone video (or photos, or an LLFF scene) to a nerfstudio-ready scene, with
no COLMAP or ffmpeg binary: PyAV decodes, pycolmap solves the poses. Everything is written to a
temporary folder next to SCENE and moved into place at the end, once the scene passes the checks ns-train
runs (:func:`tomato_nerf.checks.before_training.check_written_scene`): process-data never writes a scene ns-train refuses.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, Optional, Union

import tyro
from typing_extensions import Annotated

from tomato_nerf.capture.frames import FrameSet, extract_video_frames, import_image_folder
from tomato_nerf.capture.llff import import_llff
from tomato_nerf.capture.process import (
    ProcessSummary,
    SceneOptions,
    print_summary,
    process_frames,
    write_json,
    write_masks,
)
from tomato_nerf.progress import CONSOLE
from tomato_nerf.capture.pyramid import write_pyramid
from tomato_nerf.capture.scale import ScaleOptions, resolve_point_pairs
from tomato_nerf.capture.sfm_steps import SfmOptions
from tomato_nerf.capture.output_folder import RECORD_NAME, check_output_dir
from tomato_nerf.errors import InputError
from tomato_nerf.checks.before_training import check_written_scene
from tomato_nerf.staging import staged_dir


def _source(kind: str, data: Path) -> Dict[str, str]:
    return {"kind": kind, "data": str(data.resolve())}


def _options_record(command: Any) -> Dict[str, Any]:
    return {key: value for key, value in asdict(command).items() if key not in ("data", "output_dir")}


def _sfm_scene(command: Any, kind: str, read_frames: Callable[[Path], FrameSet]) -> ProcessSummary:
    """The video and images commands after their frame reader: output check, staging, SfM chain, summary."""
    start = time.perf_counter()
    source = _source(kind, command.data)
    check_output_dir(command.output_dir, source, command.overwrite)
    command.scale.check()
    with staged_dir(command.output_dir) as scene_dir:
        frames = read_frames(scene_dir / "images")
        points = resolve_point_pairs(
            command.scale.known_length_points, frames.names, frames.sources, frames.size, frames.source_size
        )
        record = {"source": source, "options": _options_record(command)}
        summary = process_frames(
            scene_dir, frames, kind == "video", command.sfm, command.scene, record, start, command.scale, points
        )
        check_written_scene(scene_dir, command.output_dir, console=CONSOLE)  # never a scene ns-train refuses
    print_summary(summary, command.output_dir)
    return summary


@dataclass
class VideoCommand:
    """Phone video -> frames (every Nth) -> SfM poses -> masks, sparse depth, images_2/4/8."""

    data: Path
    """The video file (.mp4, .mov, ...)."""
    output_dir: Path
    """The scene folder to write (must be empty, absent, or a scene made from the same video)."""
    every: int = 5
    """Keep every Nth frame (the paper keeps every 5th)."""
    min_sharpness_ratio: float = 0.0
    """Drop frames whose sharpness (variance of the Laplacian) is below this x the median; 0 keeps all."""
    max_frames: Optional[int] = 300
    """Keep at most this many frames, evenly spread (None: no cap)."""
    max_size: Optional[int] = 1600
    """Resize frames so that the long side is at most this (None: keep the video's size)."""
    overwrite: bool = False
    """Replace whatever the output folder holds."""
    sfm: Annotated[SfmOptions, tyro.conf.OmitArgPrefixes] = field(default_factory=SfmOptions)
    scene: Annotated[SceneOptions, tyro.conf.OmitArgPrefixes] = field(default_factory=SceneOptions)
    scale: Annotated[ScaleOptions, tyro.conf.OmitArgPrefixes] = field(default_factory=ScaleOptions)

    def run(self) -> ProcessSummary:
        def read(image_dir: Path) -> FrameSet:
            frames = extract_video_frames(
                self.data, image_dir, self.every, self.min_sharpness_ratio, self.max_frames, self.max_size
            )
            CONSOLE.log(
                f"Kept {len(frames.names)} frames (every {self.every}th of {frames.num_source_frames} decoded, "
                f"{frames.dropped_blurry} blurry dropped), {frames.size[0]}x{frames.size[1]}"
            )
            return frames

        return _sfm_scene(self, "video", read)

    def main(self) -> None:
        self.run()


@dataclass
class ImagesCommand:
    """Folder of photos (one camera, one size) -> SfM poses -> masks, sparse depth, images_2/4/8."""

    data: Path
    """The folder holding the images."""
    output_dir: Path
    """The scene folder to write (must be empty, absent, or a scene made from the same folder)."""
    min_sharpness_ratio: float = 0.0
    """Drop images whose sharpness (variance of the Laplacian) is below this x the median; 0 keeps all."""
    max_frames: Optional[int] = None
    """Keep at most this many images, evenly spread in name order (None: all)."""
    max_size: Optional[int] = 1600
    """Resize images so that the long side is at most this (None: keep their size)."""
    overwrite: bool = False
    """Replace whatever the output folder holds."""
    sfm: Annotated[SfmOptions, tyro.conf.OmitArgPrefixes] = field(default_factory=SfmOptions)
    scene: Annotated[SceneOptions, tyro.conf.OmitArgPrefixes] = field(default_factory=SceneOptions)
    scale: Annotated[ScaleOptions, tyro.conf.OmitArgPrefixes] = field(default_factory=ScaleOptions)

    def run(self) -> ProcessSummary:
        return _sfm_scene(
            self,
            "images",
            lambda image_dir: import_image_folder(self.data, image_dir, self.min_sharpness_ratio, self.max_frames, self.max_size),
        )

    def main(self) -> None:
        self.run()


@dataclass
class LlffCommand:
    """LLFF scene (poses_bounds.npy + images_N/) -> transforms.json, sparse_pc.ply, images_2/4/8."""

    data: Path
    """The LLFF scene folder (poses_bounds.npy, images_N/, optionally sparse/0/points3D.bin)."""
    output_dir: Path
    """The scene folder to write."""
    downscale: Optional[int] = None
    """Which images_N to import (None: the largest with long side <= --max-size)."""
    max_size: Optional[int] = 1600
    overwrite: bool = False
    """Replace whatever the output folder holds."""
    scene: Annotated[SceneOptions, tyro.conf.OmitArgPrefixes] = field(
        default_factory=lambda: SceneOptions(mask_method="none", sparse_depth=False)
    )

    def run(self) -> Dict[str, Any]:
        start = time.perf_counter()
        source = _source("llff", self.data)
        check_output_dir(self.output_dir, source, self.overwrite)
        if self.scene.masks is not None:
            raise InputError("--masks is not supported for LLFF imports", fix="use --mask-method plant")
        with staged_dir(self.output_dir) as scene_dir:
            transforms = import_llff(self.data, scene_dir, self.downscale, self.max_size)
            names = [Path(frame["file_path"]).name for frame in transforms["frames"]]
            size = (transforms["w"], transforms["h"])
            masks = write_masks(scene_dir, names, self.scene, None, size, size)
            coverage, mask_method = masks.coverage, masks.method
            if coverage is not None:
                for frame in transforms["frames"]:
                    frame["mask_path"] = f"masks/{Path(frame['file_path']).name}"
            if self.scene.pyramid:
                write_pyramid(scene_dir, names, self.scene.pyramid, "images")
                if coverage is not None:
                    write_pyramid(scene_dir, names, self.scene.pyramid, "masks", is_mask=True)
            write_json(scene_dir / "transforms.json", transforms)
            summary = {
                "frames": len(names),
                "image_size": list(size),
                "source_level": transforms["llff_source_level"],
                "focal_px": transforms["fl_x"],
                "sparse_points": "ply_file_path" in transforms,
                "mask_coverage": coverage,
                "mask_method": mask_method,
                "seconds": time.perf_counter() - start,
            }
            write_json(scene_dir / RECORD_NAME, {"source": source, "options": _options_record(self), "summary": summary})
            check_written_scene(scene_dir, self.output_dir, console=CONSOLE)
        CONSOLE.print(
            f"[bold green]Imported {len(names)} LLFF views ({size[0]}x{size[1]}, from {summary['source_level']}) "
            f"to {self.output_dir}[/bold green]"
        )
        return transforms

    def main(self) -> None:
        self.run()


@dataclass
class ProcessData:
    """Make a training-ready nerfstudio scene from a phone video, a folder of photos or an LLFF scene:
    frames, pycolmap poses, plant masks, sparse depth and images_2/4/8, without COLMAP or ffmpeg binaries."""

    command: tyro.conf.OmitArgPrefixes[
        tyro.conf.OmitSubcommandPrefixes[
            Union[
                Annotated[VideoCommand, tyro.conf.subcommand(name="video")],
                Annotated[ImagesCommand, tyro.conf.subcommand(name="images")],
                Annotated[LlffCommand, tyro.conf.subcommand(name="llff")],
            ]
        ]
    ]

    def main(self) -> None:
        self.command.main()
