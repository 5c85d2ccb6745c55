"""``make_scene``: render a synthetic plant to a nerfstudio dataset folder with exact ground truth.

Folder layout (written to a temporary folder next to ``output`` and renamed into place at the end)::

    images/frame_00000.png   RGB
    masks/frame_00000.png    uint8, 255 = plant or pot, 0 = background
    depth/frame_00000.png    uint16 z-depth in millimetres (nerfstudio depth_unit_scale_factor 1e-3), 0 = background
    transforms.json          nerfstudio format, OpenGL camera-to-world, train/val/test_filenames
    gt_points.ply            the true surface, metres, same world frame, normals + albedo + part labels
    scene.json               metadata (kind, seed, sizes, bounding box, orbit, fruit list, background kind)
    traits_truth.json        the target plant's true traits (every fruit, plant height), see synth/truth.py
    preview.png              contact sheet of a few views
    video.mp4                with ``video=True``: frame k = view k, see :mod:`tomato_nerf.synth.video`
"""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path
from typing import Callable, Optional

import cv2
import numpy as np
from PIL import Image

from tomato_nerf.checks.before_training import check_written_scene
from tomato_nerf.errors import InputError
from tomato_nerf.progress import CONSOLE
from tomato_nerf.staging import staged_dir
from tomato_nerf.synth.appearance import exposure_gains
from tomato_nerf.synth.cameras import CameraPath, fit_orbit_radius, orbit_cameras, path_cameras
from tomato_nerf.synth.growth import grown_plant
from tomato_nerf.synth.marker import MARKER_DICTIONARY, MAX_MARKER_SIZE, dictionary_size, place_marker, views_seeing_marker
from tomato_nerf.synth.plant import KINDS, build_plant
from tomato_nerf.synth.render import Renderer
from tomato_nerf.synth.scene_folder import (
    FRAME_FILE,
    TEST_EVERY,
    SceneInfo,
    read_scene_json,
    write_preview,
    write_scene_json,
    write_transforms,
)
from tomato_nerf.synth.surface_points import sample_surface, write_ply
from tomato_nerf.synth.surroundings import BACKGROUNDS, TEXTURES, build_surroundings
from tomato_nerf.synth.truth import TRUTH_FILE, write_truth
from tomato_nerf.synth.video import VIDEO_FILE, VideoWriter

__all__ = ["FRAME_FILE", "SceneInfo", "make_scene", "validate"]


def validate(
    output: Path,
    kind: str,
    views: int,
    res: int,
    fov_deg: float,
    supersample: int,
    gt_points: int,
    height_jitter: float,
    background: str = "infinity",
    background_texture: str = "random",
    wobble: float = 0.0,
    marker_size: float = 0.0,
    marker_id: int = 0,
) -> None:
    """Raise :class:`InputError` for unusable settings or an output path we must not overwrite."""
    if not 0.0 <= marker_size <= MAX_MARKER_SIZE:
        raise InputError(
            f"--marker-size must be between 0 and {MAX_MARKER_SIZE:g} m (got {marker_size})",
            fix="give the side of the marker's black square in metres, e.g. --marker-size 0.10, or 0 for no marker",
        )
    if marker_size > 0 and not 0 <= marker_id < dictionary_size(MARKER_DICTIONARY):
        raise InputError(
            f"--marker-id must be between 0 and {dictionary_size(MARKER_DICTIONARY) - 1} ({MARKER_DICTIONARY}), got {marker_id}"
        )
    if background not in BACKGROUNDS:
        raise InputError(f"unknown --background '{background}'", fix=f"use one of {', '.join(BACKGROUNDS)}")
    if background_texture not in TEXTURES:
        raise InputError(f"unknown --background-texture '{background_texture}'", fix=f"use one of {', '.join(TEXTURES)}")
    if background_texture != "random" and background != "near":
        raise InputError(
            f"--background-texture {background_texture} needs --background near (the background at infinity has no floor or walls)",
            fix="add --background near, or drop --background-texture",
        )
    if not 0.0 <= wobble <= 0.2:
        raise InputError(f"--wobble must be between 0 and 0.2 m (got {wobble})")
    if kind not in KINDS:
        raise InputError(f"unknown plant kind '{kind}'", fix=f"use one of {', '.join(KINDS)}")
    if views < 2:
        raise InputError(f"--views must be at least 2 (got {views})", fix="give e.g. --views 100")
    if res < 8:
        raise InputError(f"--res must be at least 8 pixels (got {res})", fix="give e.g. --res 128")
    if not 10.0 <= fov_deg <= 120.0:
        raise InputError(f"--fov must be between 10 and 120 degrees (got {fov_deg})")
    if supersample < 1 or supersample % 2 == 0:
        raise InputError(f"--supersample must be an odd number >= 1 (got {supersample})", fix="use 1 or 3")
    if gt_points < 100:
        raise InputError(f"--gt-points must be at least 100 (got {gt_points})")
    if not 0.0 <= height_jitter <= 0.2:
        raise InputError(f"--height-jitter must be between 0 and 0.2 m (got {height_jitter})")
    if output.exists() or output.is_symlink():
        if not output.is_dir():
            raise InputError("output exists and is not a folder", path=output, fix="choose a new folder name")
        if any(output.iterdir()) and read_scene_json(output) is None:
            raise InputError(
                "output folder exists, is not empty and is not an earlier synth scene",
                path=output,
                fix="choose a new folder, or remove this one",
            )
    ancestor = output.parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise InputError(f"cannot create the output folder: {ancestor} is not a folder", path=output)
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise InputError(f"cannot write the output folder: no write permission in {ancestor}", path=output)


def make_scene(
    output: Path,
    kind: str = "tomato",
    views: int = 100,
    res: int = 128,
    seed: int = 0,
    fov_deg: float = 50.0,
    elevation_deg: float = 10.0,
    height_jitter: float = 0.0,
    supersample: int = 3,
    gt_points: int = 200_000,
    fill: float = 0.92,
    background: str = "infinity",
    specular: bool = False,
    exposure_drift: bool = False,
    progress: Optional[Callable[[int, int], None]] = None,
    background_texture: str = "random",
    wobble: float = 0.0,
    video: bool = False,
    marker_size: float = 0.0,
    marker_id: int = 0,
    path: CameraPath = CameraPath(),
    neighbour_distance: float = 0.0,
    stem_top: float = 0.0,
    age_days: Optional[float] = None,
) -> SceneInfo:
    """Build the ``kind`` plant for ``seed``, render ``views`` orbit views of ``res x res`` and write the folder.

    ``elevation_deg``: the cameras' constant height is ``centre_z + radius * tan(elevation)``, looking at the
    plant's centre; the horizontal orbit radius is the smallest at which the plant keeps within ``fill`` of
    the half-frame. ``supersample`` (odd): ``s x s`` rays per pixel for colour; mask/depth use the centre ray.
    ``background``: ``infinity`` (a function of the ray direction only) or ``near`` (floor, walls and
    neighbouring plants ray-cast with parallax, see :mod:`tomato_nerf.synth.surroundings`); masks, depth
    and ``gt_points.ply`` are the target plant's either way. ``specular`` / ``exposure_drift``: see
    :mod:`tomato_nerf.synth.appearance`. ``progress(done, total)`` is called after each view.
    ``background_texture`` (near only): ``random`` or ``regular`` (periodic tiles / panes and copies of the
    target as neighbours, :func:`tomato_nerf.synth.surroundings.regular_surroundings`). ``wobble`` (m): smooth
    height / radius variation along the orbit (:func:`tomato_nerf.synth.cameras.wobble_offsets`). ``video``:
    also write ``video.mp4``, frame k = view k. ``marker_size`` (m, 0 = none) / ``marker_id``: a printed
    DICT_4X4_50 ArUco marker flat on the ground beside the pot (:mod:`tomato_nerf.synth.marker`); not part
    of the plant's masks or truth; its true corners go to ``scene.json`` ('marker'). ``path``: orbit radius, partial
    orbit, a second loop (:class:`tomato_nerf.synth.cameras.CameraPath`). ``neighbour_distance`` (m, near random
    only, 0 = 1.6-1.9 m): how far the rows of neighbouring plants stand from the target. ``stem_top`` (m above the
    floor, 0 = the kind's 0.7-0.9 m): a seedling (under 0.45 m: leaves only) or a tall plant
    (:func:`tomato_nerf.synth.plant.build_plant`). ``age_days``: the plant that grows with age instead, the same seed
    keeping its older organs at a later age (:func:`tomato_nerf.synth.growth.grown_plant`; not with ``stem_top``).
    """
    start = time.perf_counter()
    output = Path(output).expanduser().absolute()
    validate(
        output, kind, views, res, fov_deg, supersample, gt_points, height_jitter, background, background_texture, wobble, marker_size, marker_id
    )

    if age_days is not None and (age_days < 0 or stem_top):
        raise InputError(f"--age {age_days:g}: " + ("an age is 0 days or more" if age_days < 0 else
                         "a stem top sets the plant's height too"), path=output, fix="give an age of 0 days or more alone")
    plant = grown_plant(kind, seed, age_days) if age_days is not None else build_plant(kind, seed, stem_top or None)
    lo, hi = plant.aabb()
    center = 0.5 * (lo + hi)
    cloud = sample_surface(plant, gt_points, seed)
    fit_points = cloud.points[:: max(len(cloud.points) // 20000, 1)]
    elevations = path.elevations(elevation_deg)

    def orbit_radius(points: np.ndarray) -> float:
        return path.radius or max(fit_orbit_radius(points, center, fov_deg, el, fill) for el in elevations)

    radius = orbit_radius(fit_points)
    marker = None
    if marker_size > 0:  # placed for the plant's framing, then the orbit frames plant and marker sheet together
        framing = orbit_cameras(center, radius, float(center[2] + radius * np.tan(np.radians(elevation_deg))), views, res, fov_deg)
        marker = place_marker(plant, framing, marker_size, marker_id)
        radius = orbit_radius(np.concatenate([fit_points, marker.sheet_corners()]))
    camera_height = float(center[2] + radius * np.tan(np.radians(elevation_deg)))
    cameras = path_cameras(
        center, radius, views, res, fov_deg, elevations, path.arc_deg, height_jitter, np.random.default_rng([seed, 5]), wobble
    )
    surroundings = (
        build_surroundings(kind, seed, radius, plant, background_texture, neighbour_distance) if background == "near" else None
    )
    renderer = Renderer(plant, seed, cameras, supersample, surroundings=surroundings, specular=specular)
    renderer.marker = marker
    gains = exposure_gains(seed, views) if exposure_drift else None

    with contextlib.ExitStack() as stack:
        try:
            tmp = stack.enter_context(staged_dir(output))  # replaces output only when the scene is complete
        except OSError as error:
            raise InputError(f"cannot write next to the output folder ({error.strerror})", path=output) from error
        for sub in ("images", "masks", "depth"):
            (tmp / sub).mkdir()
        previews = set(np.linspace(0, views - 1, min(views, 8)).round().astype(int).tolist())
        tiles = {}
        writer = stack.enter_context(VideoWriter(tmp / VIDEO_FILE)) if video else None
        for k, cam in enumerate(cameras):
            out = renderer.render(cam, None if gains is None else gains[k])
            if writer is not None:
                writer.write(out.rgb)
            name = FRAME_FILE.format(k)
            Image.fromarray(out.rgb).save(tmp / "images" / name)
            Image.fromarray(np.where(out.mask, 255, 0).astype(np.uint8), mode="L").save(tmp / "masks" / name)
            depth_mm = np.clip(np.round(out.depth * 1000.0), 0, 65535).astype(np.uint16)
            if not cv2.imwrite(str(tmp / "depth" / name), depth_mm):
                raise OSError(f"could not write {tmp / 'depth' / name}")
            if k in previews:
                tiles[k] = out.rgb
            if progress is not None:
                progress(k + 1, views)
        if writer is not None:
            writer.close()  # before the folder is renamed into place
        test = [k for k in range(views) if k % TEST_EVERY == 0]
        train = [k for k in range(views) if k % TEST_EVERY != 0]
        write_transforms(tmp / "transforms.json", cameras, train, test)
        # the checks ns-train runs; a scene too small to train (tests use 2-3 views) is written with a warning
        check_written_scene(tmp, output, fatal=False, console=CONSOLE)
        write_ply(tmp / "gt_points.ply", cloud)
        write_truth(tmp / TRUTH_FILE, plant)
        write_preview(tmp / "preview.png", [tiles[k] for k in sorted(tiles)])
        info = SceneInfo(
            path=output,
            kind=kind,
            seed=seed,
            views=views,
            res=res,
            fov_deg=float(fov_deg),
            elevation_deg=float(elevation_deg),
            plant_height=float(hi[2]),
            bbox_min=lo.tolist(),
            bbox_max=hi.tolist(),
            orbit_center=center.tolist(),
            orbit_radius=float(radius),
            camera_height=camera_height,
            fruit_count=plant.fruit.n,
            train_indices=train,
            test_indices=test,
            background=background,
            specular=specular,
            exposure_drift=exposure_drift,
            background_texture=background_texture if background == "near" else "random",
            wobble=float(wobble),
            video=bool(video),
        )
        info.seconds = time.perf_counter() - start
        if marker is not None:
            marker = dict(marker.describe(), views_seeing_whole_sheet=views_seeing_marker(marker, plant, cameras)[0])
        write_scene_json(tmp / "scene.json", info, plant, cloud, supersample, height_jitter, surroundings, gains, cameras, marker)
    return info


