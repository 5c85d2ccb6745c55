"""One Cycles-world scene, rendered once into a cache folder laid out as ``tomato-nerf synth`` lays out its own:

    images/frame_00000.png   the phone's photos (8-bit sRGB)
    video.mp4                with ``video``: the same views as an H.264 video (frame k = view k), motion-blurred
    masks/frame_00000.png    the target: the plant with its pot and soil (255), ray cast from the meshes
    depth/frame_00000.png    uint16 z-depth in millimetres of what the pixel sees (0: sky)
    transforms.json          nerfstudio poses (OpenGL camera-to-world), the OPENCV camera with the phone's k1
    scene.json               the scene's description, ``world: cycles``, the marker's true corners
    traits_truth.json        fruit (centre, radii, axis, colour, USDA stage), height, stem, internodes, leaves
    gt_points.ply            area-uniform points on the target's surface (synth's part ids)
    preview.png              a contact sheet of 8 views

The folder is written under a temporary name and renamed when whole: an interrupted render leaves no scene.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import List, Optional

import cv2
import numpy as np
from PIL import Image

from benchmarks.cycles_world import blender
from benchmarks.cycles_world.greenhouse import (
    MARKER_DICTIONARY, GreenhouseOptions, greenhouse, marker_bitmap, marker_sheet, quad,
)
from benchmarks.cycles_world.phone import PhoneOptions, phone_frame
from benchmarks.cycles_world.plant import Mesh, build_plant, surface_points
from benchmarks.cycles_world.truth_rays import TruthRays
from tomato_nerf.point_cloud_io import write_ply
from tomato_nerf.progress import progress_bar
from tomato_nerf.synth.cameras import PinholeCamera, focal_from_fov, path_cameras
from tomato_nerf.synth.scene_folder import FRAME_FILE, TEST_EVERY, write_preview, write_transforms
from tomato_nerf.synth.video import VIDEO_FILE, VideoWriter

VIDEO_CRF = 23
"""A phone's H.264 is lossier than the synth world's (14): libx264's default rate factor."""

GENERATOR = "benchmarks.cycles_world"


@dataclass(frozen=True)
class CyclesScene:
    """What a Cycles-world scene holds and how the phone films it."""

    kind: str = "tomato"
    seed: int = 2001
    views: int = 40
    res: int = 256
    fov_deg: float = 50.0
    elevation_deg: float = 20.0
    radius: float = 1.1
    """Horizontal orbit radius (m) round the stem."""
    marker_size: float = 0.15
    """Side of the printed ArUco marker's black square (m); 0: no marker."""
    gt_points: int = 20000
    render: blender.RenderOptions = field(default_factory=blender.RenderOptions)
    phone: PhoneOptions = field(default_factory=PhoneOptions)
    house: GreenhouseOptions = field(default_factory=GreenhouseOptions)
    neighbours: bool = True
    video: bool = False
    """Also ``video.mp4`` (H.264, frame k = view k), every view with the motion blur of a walking phone."""
    motion_blur: float = 0.05
    """Shutter time as a share of the step between views: a 1/60 s exposure walking 0.5 m/s round a 1.1 m orbit in
    40 views (0.17 m a step) moves the phone 8 mm while the shutter is open."""


def render_scene(spec: CyclesScene, folder: Path) -> Path:
    """Render ``spec`` into ``folder`` (module docstring); returns ``folder``."""
    blender.require_bpy()
    start = time.perf_counter()
    plant = build_plant(spec.kind, spec.seed)
    meshes: List[Mesh] = list(plant.meshes)
    meshes += greenhouse(spec.kind, spec.seed, spec.house if spec.neighbours else replace(spec.house, neighbours_per_row=0))
    pages, uvs, marker = {}, {}, None
    if spec.marker_size > 0:
        page, cells, margin = marker_bitmap(0)
        centre = np.array([spec.radius * 0.45 * math.cos(0.6), spec.radius * 0.45 * math.sin(0.6), 0.0])
        sheet, square = marker_sheet(spec.marker_size, centre, 0.6 + 0.3, cells, margin)
        v, f = quad(sheet)
        meshes.append(Mesh("marker_0", v, f, "marker", "marker", target=False))
        pages["marker_0"] = page
        uvs["marker_0"] = np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]])
        marker = {"dictionary": MARKER_DICTIONARY, "size": spec.marker_size, "markers": [{"id": 0, "corners": square.tolist()}]}
    blender.build_scene(meshes, spec.render, pages, uvs)
    rays = TruthRays(meshes)
    centre = np.array([0.0, 0.0, 0.5 * plant.truth["plant_height"]])
    cameras = path_cameras(centre, spec.radius, spec.views, spec.res, spec.fov_deg, [spec.elevation_deg])
    fx = focal_from_fov(spec.res, spec.fov_deg)
    if spec.video:
        blender.animate_camera([camera.c2w for camera in cameras], spec.motion_blur)
    tmp = folder.with_name(folder.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    for sub in ("images", "masks", "depth"):
        (tmp / sub).mkdir(parents=True)
    rng = np.random.default_rng([spec.seed, 5])
    phase = float(rng.uniform(0, 2 * np.pi))
    tiles = []
    video = VideoWriter(tmp / VIDEO_FILE, crf=VIDEO_CRF) if spec.video else None
    with progress_bar() as progress:
        for k in progress.track(range(len(cameras)), description=f"Cycles: {spec.kind} {spec.seed}, {spec.views} views"):
            camera = cameras[k]
            blender.set_camera(camera.c2w, camera.width, camera.height, fx, frame=k + 1 if spec.video else 0)
            raw = tmp / "raw.png"
            blender.render_photo(raw, spec.render)
            photo = np.asarray(Image.open(raw).convert("RGB"))
            mask, depth = rays.view(camera)
            photo, mask, depth = phone_frame(photo, mask, depth, k, fx, spec.phone, rng, phase)
            name = FRAME_FILE.format(k)
            Image.fromarray(photo).save(tmp / "images" / name)
            Image.fromarray(mask.astype(np.uint8) * 255).save(tmp / "masks" / name)
            cv2.imwrite(str(tmp / "depth" / name), np.clip(np.round(depth * 1000.0), 0, 65535).astype(np.uint16))
            if k % max(1, len(cameras) // 8) == 0 and len(tiles) < 8:
                tiles.append(photo)
            if video is not None:
                video.write(photo)
    if video is not None:
        video.close()
    (tmp / "raw.png").unlink(missing_ok=True)
    test = list(range(0, len(cameras), TEST_EVERY))
    train = [k for k in range(len(cameras)) if k not in test]
    write_transforms(tmp / "transforms.json", cameras, train, test, k1=spec.phone.k1)
    points, parts = surface_points(plant.meshes, spec.gt_points, spec.seed)
    part_codes = {"stem": 1, "leaf": 2, "fruit": 3, "calyx": 2, "pot": 4, "soil": 5}  # tomato_nerf.synth's part ids
    write_ply(tmp / "gt_points.ply", points, np.full((len(points), 3), 0.5),
              part=np.array([part_codes[p] for p in parts], dtype=np.uint8))
    (tmp / "traits_truth.json").write_text(json.dumps(plant.truth, indent=2))
    write_preview(tmp / "preview.png", tiles)
    info = {
        "generator": GENERATOR, "world": "cycles", "format_version": 1, "spec": asdict(spec),
        "kind": spec.kind, "seed": spec.seed, "views": spec.views, "res": spec.res, "fov_deg": spec.fov_deg,
        "elevation_deg": spec.elevation_deg, "orbit_center": centre.tolist(), "orbit_radius": spec.radius,
        "camera_height": float(cameras[0].position[2]), "plant_height": plant.truth["plant_height"],
        "fruit_count": plant.truth["fruit_count"], "train_indices": train, "test_indices": test, "units": "metres",
        "up": [0.0, 0.0, 1.0], "background": "near", "test_every": TEST_EVERY,
        "depth": {"file_format": "uint16 png", "unit_scale_factor": 1e-3, "kind": "z-depth along the camera axis"},
        "seconds": round(time.perf_counter() - start, 1),
    }
    if spec.video:
        info["video_file"] = {"file": VIDEO_FILE, "frames": spec.views, "frame_to_view": "frame k (0-based) = view k"}
    if marker is not None:
        info["marker"] = marker
    (tmp / "scene.json").write_text(json.dumps(info, indent=2))
    if folder.exists():
        shutil.rmtree(folder)
    tmp.rename(folder)
    return folder
