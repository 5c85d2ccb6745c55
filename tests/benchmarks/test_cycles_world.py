"""The Cycles world (benchmarks/cycles_world): its plant and truth, the phone's lens, the truth rays, and one small
render through Blender's Cycles (the `worlds` extra, installed by `make test` where bpy has wheels)."""

from __future__ import annotations

import json
import platform
import sys

import numpy as np
import pytest
from PIL import Image

from benchmarks.cycles_world.catalogue import load_catalogue
from benchmarks.cycles_world.phone import PhoneOptions, distortion_maps, phone_frame
from benchmarks.cycles_world.plant import KINDS, RIPENESS_RAMP, Mesh, build_plant, ripeness_colour, surface_points
from benchmarks.cycles_world.truth_rays import TruthRays
from tomato_nerf.synth.cameras import PinholeCamera, look_at
from tomato_nerf.synth.lighting import linear_to_srgb, srgb_to_linear
from tomato_nerf.traits.ripeness import USDA_STAGES, hue_angle, lab_of, usda_stage

BPY_WHEELS = sys.version_info[:2] == (3, 11) and platform.machine() == "x86_64"


@pytest.mark.parametrize("kind", ["tomato", "cherry"])
def test_the_plant_truth_is_what_its_meshes_hold(kind):
    plant = build_plant(kind, 2001)
    truth, spec = plant.truth, KINDS[kind]
    target = [m for m in plant.meshes if m.target and m.part not in ("pot", "soil")]
    assert truth["fruit_count"] == len([m for m in target if m.part == "fruit"]) == len(truth["fruit"])
    assert truth["plant_height"] == pytest.approx(max(m.vertices[:, 2].max() for m in target))
    leaves = truth["structure"]["leaves"]
    assert truth["structure"]["leaf_area"] == pytest.approx(sum(leaf["one_sided_area"] for leaf in leaves))
    assert 0.03 < truth["structure"]["leaf_area"] < 1.0 and len(leaves) >= 6
    for fruit in truth["fruit"]:
        r, _, polar = fruit["radii"]
        assert spec.fruit_radius[0] <= r <= spec.fruit_radius[1] and spec.oblate[0] <= polar / r <= spec.oblate[1]
        assert abs(np.linalg.norm(fruit["axis"]) - 1) < 1e-9 and fruit["axis"][2] >= np.cos(np.radians(20)) - 1e-9
    centres = np.array([f["centre"] for f in truth["fruit"]])
    radii = np.array([f["radii"][0] for f in truth["fruit"]])
    by_truss = np.array([f["truss"] for f in truth["fruit"]])
    for k in range(1, len(centres)):  # consecutive fruit of a truss touch (within 2 mm), none sits inside another
        if by_truss[k] == by_truss[k - 1]:
            gap = np.linalg.norm(centres[k] - centres[k - 1]) - radii[k] - radii[k - 1]
            assert -0.002 < gap < 0.002


def test_the_ripeness_ramp_runs_through_every_usda_stage_in_order():
    stages = [usda_stage(float(hue_angle(lab_of(np.array([ripeness_colour(r)])))[0])) for r in RIPENESS_RAMP[:, 0]]
    assert stages == list(USDA_STAGES)


def test_surface_points_lie_on_the_target_with_its_pot_and_follow_area():
    plant = build_plant("tomato", 2001)
    points, parts = surface_points(plant.meshes, 20000, 0)
    leaf_area = sum(m.area() for m in plant.meshes if m.target and m.part == "leaf")
    total = sum(m.area() for m in plant.meshes if m.target)
    assert (parts == "leaf").mean() == pytest.approx(leaf_area / total, abs=0.02)
    assert points[:, 2].min() >= 0.0 and set(parts) == {"stem", "leaf", "fruit", "calyx", "pot", "soil"}  # no floor


def test_the_lens_map_inverts_the_radial_model():
    fx, k1, size = 200.0, -0.04, 256
    map_x, map_y = distortion_maps(size, size, fx, k1)
    row, col = 20, 230  # an output (distorted) pixel near the corner
    xu, yu = (map_x[row, col] + 0.5 - size / 2) / fx, (map_y[row, col] + 0.5 - size / 2) / fx
    r2 = xu ** 2 + yu ** 2
    assert xu * (1 + k1 * r2) * fx + size / 2 == pytest.approx(col + 0.5, abs=1e-3)
    assert yu * (1 + k1 * r2) * fx + size / 2 == pytest.approx(row + 0.5, abs=1e-3)


def test_srgb_round_trip_and_a_phone_frame_keeps_its_mask_on_the_plant():
    x = np.linspace(0, 1, 101)
    assert linear_to_srgb(srgb_to_linear(x)) == pytest.approx(x, abs=1e-6)
    photo = np.full((64, 64, 3), 120, np.uint8)
    mask = np.zeros((64, 64), bool)
    mask[28:36, 28:36] = True
    out, moved, depth = phone_frame(photo, mask, np.ones((64, 64), np.float32), 0, 60.0,
                                    PhoneOptions(exposure_stops=0.0), np.random.default_rng(0), 0.0)
    assert moved[28:36, 28:36].all() and moved.sum() == pytest.approx(64, abs=8)  # the centre barely moves
    assert abs(float(out.mean()) - 120) < 2 and out.std() > 0.5  # noise, no bias


def test_truth_rays_give_the_target_and_its_z_depth():
    near = Mesh("plant", np.array([[-0.1, -0.1, 0.0], [0.1, -0.1, 0.0], [0.1, 0.1, 0.0], [-0.1, 0.1, 0.0]]),
                np.array([[0, 1, 2], [0, 2, 3]]), "leaf", "leaf")
    wall = Mesh("wall", np.array([[-5, -5, -1.0], [5, -5, -1.0], [5, 5, -1.0], [-5, 5, -1.0]]),
                np.array([[0, 1, 2], [0, 2, 3]]), "floor", "floor", target=False)
    camera = PinholeCamera(32, 32, 40.0, 40.0, 16.0, 16.0, look_at(np.array([0.0, 0.0, 2.0]), np.zeros(3), up=(0, 1, 0)))
    mask, depth = TruthRays([near, wall]).view(camera)
    assert mask[16, 16] and not mask[0, 0]
    assert depth[16, 16] == pytest.approx(2.0, abs=1e-4) and depth[0, 0] == pytest.approx(3.0, abs=1e-4)  # z, not range


def test_the_catalogue_splits_its_scenes_and_release_seeds_differ_from_tuning():
    catalogue = load_catalogue()
    tuning = {e.seed for e in catalogue.scenes.values() if e.split == "tuning"}
    release = [e for e in catalogue.scenes.values() if e.split == "release"]
    assert not tuning & {e.seed for e in release}
    photos = [e for e in release if not e.video]
    assert sorted(e.kind for e in photos) == ["cherry", "cherry", "tomato", "tomato"]
    assert sorted(e.seed for e in release if e.video) == sorted(e.seed for e in photos)  # and a video of each


def test_a_small_cycles_render_writes_a_whole_scene_folder(tmp_path):
    if not BPY_WHEELS:
        pytest.skip("bpy has wheels for CPython 3.11 on x86_64 only")
    from benchmarks.cycles_world.blender import RenderOptions
    from benchmarks.cycles_world.scene import CyclesScene, render_scene

    spec = CyclesScene(views=2, res=64, gt_points=500, neighbours=False, render=RenderOptions(samples=4), video=True)
    folder = render_scene(spec, tmp_path / "scene")
    assert not (tmp_path / "scene.partial").exists()
    transforms = json.loads((folder / "transforms.json").read_text())
    assert len(transforms["frames"]) == 2 and transforms["k1"] == spec.phone.k1
    photo = np.asarray(Image.open(folder / "images" / "frame_00000.png")).astype(float)
    mask = np.asarray(Image.open(folder / "masks" / "frame_00000.png")) > 0
    assert 0.01 < mask.mean() < 0.5
    # the plant is greener than what surrounds it: the mask lies on the rendered plant
    greenness = photo[..., 1] - (photo[..., 0] + photo[..., 2]) / 2
    assert greenness[mask].mean() > greenness[~mask].mean() + 5
    import av

    with av.open(str(folder / "video.mp4")) as container:
        frames = [frame.to_ndarray(format="rgb24") for frame in container.decode(video=0)]
    assert len(frames) == 2 and np.abs(frames[0].astype(float) - photo).mean() < 12  # frame k = view k
    truth = json.loads((folder / "traits_truth.json").read_text())
    assert truth["fruit_count"] == len(truth["fruit"]) and json.loads((folder / "scene.json").read_text())["world"] == "cycles"
