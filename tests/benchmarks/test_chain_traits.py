"""The chain to traits (issue 26): a capture scene naming a capture condition, its traits truth, and traits scored in
process-data's frame at the marker's scale. No rendering, no SfM, no training: the synth scene is a plant's true
surface and truth with hand-made cameras, the processed scene the same world moved by a similarity."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from benchmarks import capture_conditions, capture_greenhouse, scenes
from benchmarks.run_one import traits_row
from benchmarks.tables import chain_traits_misses, chain_traits_table
from tomato_nerf.errors import InputError

VIEWS = 12
RADIUS = 1.4
APPLIED = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, -1.0, 0.0, 0.0]])  # process-data's axis swap
ROTATION = Rotation.from_euler("xyz", [25, -40, 70], degrees=True).as_matrix()
OFFSET = np.array([0.3, -1.2, 0.8])


@pytest.fixture(scope="module")
def synth_scene(tmp_path_factory) -> Path:
    """A synth scene folder without images: a tomato's true surface (40k points), traits_truth.json, scene.json and
    a 12-view level orbit's cameras (~0.1 s)."""
    from tomato_nerf.synth.cameras import look_at
    from tomato_nerf.synth.plant import build_plant
    from tomato_nerf.synth.scene_folder import GENERATOR
    from tomato_nerf.synth.surface_points import sample_surface, write_ply
    from tomato_nerf.synth.truth import write_truth

    folder = tmp_path_factory.mktemp("chain_traits") / "synth"
    folder.mkdir()
    plant = build_plant("tomato", 11)
    write_ply(folder / "gt_points.ply", sample_surface(plant, 40_000, 11))
    write_truth(folder / "traits_truth.json", plant)
    lo, hi = plant.aabb()
    centre = 0.5 * (lo + hi)
    frames = []
    for k in range(VIEWS):
        az = 2 * np.pi * k / VIEWS
        position = centre + np.array([RADIUS * np.cos(az), RADIUS * np.sin(az), 0.5])
        frames.append({"file_path": f"images/frame_{k:05d}.png", "transform_matrix": look_at(position, centre).tolist()})
    (folder / "transforms.json").write_text(json.dumps({"frames": frames}))
    (folder / "scene.json").write_text(json.dumps({
        "generator": GENERATOR, "kind": "tomato", "seed": 11, "views": VIEWS, "res": 16, "fov_deg": 50.0,
        "elevation_deg": 20.0, "plant_height": float(hi[2]), "bbox_min": lo.tolist(), "bbox_max": hi.tolist(),
        "orbit_center": centre.tolist(), "orbit_radius": RADIUS, "camera_height": float(centre[2] + 0.5),
        "fruit_count": plant.fruit.n,
    }))
    return folder


def _processed(folder: Path, synth: Path, scale: float, metric: bool = True) -> Path:
    """What process-data writes for ``synth`` when its marker makes the world ``scale`` times too large: poses in
    x -> A (scale R x + t) (A: applied_transform), transforms.json saying metres, the camera orbit radius in
    process_data.json, and the exported cloud of a perfect reconstruction (``cloud.ply``, the frame before A)."""
    from tomato_nerf.point_cloud_io import read_ply, write_ply

    folder.mkdir(parents=True)
    to_original = np.eye(4)
    to_original[:3, :3], to_original[:3, 3] = scale * ROTATION, OFFSET
    applied = np.vstack([APPLIED, [0.0, 0.0, 0.0, 1.0]])
    frames, sources = [], {}
    for k, frame in enumerate(json.loads((synth / "transforms.json").read_text())["frames"]):
        c2w = applied @ to_original @ np.asarray(frame["transform_matrix"])
        c2w[:3, :3] /= scale  # a rotation again
        name = f"frame_{k + 1:05d}.png"
        frames.append({"file_path": f"images/{name}", "transform_matrix": c2w.tolist()})
        sources[name] = Path(frame["file_path"]).name
    meta = {"frames": frames, "applied_transform": APPLIED.tolist()}
    summary = {"camera_orbit_radius": scale * RADIUS, "metric_scale": None}
    if metric:
        meta["metric_scale"] = summary["metric_scale"] = {"metres_per_unit": 1.0, "uncertainty": 0.003, "source": "aruco"}
    (folder / "transforms.json").write_text(json.dumps(meta))
    (folder / "process_data.json").write_text(json.dumps({"frames": sources, "summary": summary}))
    truth = read_ply(synth / "gt_points.ply")
    write_ply(folder / "cloud.ply", scale * truth.points @ ROTATION.T + OFFSET, truth.colors)
    return folder


@pytest.fixture
def capture_cache(monkeypatch, tmp_path, synth_scene):
    """The capture benchmark's caches pointed at ``tmp_path`` (its run folder) and ``synth_scene`` (every capture's
    render): the kinds cached_scene is asked for are recorded; running process-data fails the test."""
    asked = []

    def cached_scene(name, kind, seed, progress=None):
        asked.append((name, kind, seed))
        return synth_scene, None

    def no_process_data(name, seed):
        raise AssertionError(f"process-data was run on {name} seed {seed}: the run folder holds it")

    monkeypatch.setattr(capture_greenhouse, "cached_scene", cached_scene)
    monkeypatch.setattr(capture_greenhouse, "RUN_DIR", tmp_path / "capture_runs")
    monkeypatch.setattr(scenes, "_process_capture", no_process_data)
    return asked


def _scene(tmp_path: Path, capture: str = "marker-down20", seed: int = 301) -> scenes.Scene:
    spec = scenes.SceneSpec(kind="capture", capture=capture, seed=seed)
    return scenes.builder(spec, scenes.load_scenes())(tmp_path / "benchmark_scenes" / f"capture-{capture}-s{seed}")


def test_a_capture_scene_naming_a_condition_is_that_conditions_capture_with_the_traits_truth(tmp_path, synth_scene, capture_cache):
    """A condition name that fell back to a capture benchmark kind (or to none) would render another capture; a
    capture scene without traits truth would not score traits; the run folder must be the sweep's (no second
    process-data run)."""
    assert scenes.capture_kind("marker-down20") is capture_conditions.CONDITIONS["marker-down20"]
    assert scenes.capture_kind("near-random-images") is capture_greenhouse.KINDS["near-random-images"]
    with pytest.raises(InputError, match="unknown capture 'down99'"):
        scenes.capture_kind("down99")
    spec = scenes.load_scenes().scenes["capture-marker-down20-s301"]
    assert (spec.kind, spec.capture, spec.seed) == ("capture", "marker-down20", 301)
    assert spec.seed in capture_conditions.SPLITS["tuning"]

    _processed(tmp_path / "capture_runs" / "marker-down20-s301", synth_scene, 1.0)
    scene = _scene(tmp_path)
    ((name, kind, seed),) = capture_cache
    assert (name, seed) == ("marker-down20", 301) and kind.marker_size == 0.15 and kind.views == 48 and kind.elevation == 20.0
    assert scene.traits_truth == synth_scene / "traits_truth.json" and scene.truth == synth_scene / "gt_points.ply"
    assert (scene.path / "process_data.json").exists()  # the run folder copied, not processed again
    assert scene.capture_score["capture"] == "marker-down20" and scene.capture_score["scale_error"] == pytest.approx(0.0, abs=1e-9)
    assert scene.capture_score["expected"] == 48 and scene.capture_score["registered"] == VIEWS  # the condition's views
    assert scene.capture_score["rotation_deg_max"] < 1e-5 and scene.capture_score["position_rel_max"] < 1e-9
    corner = np.array([0.1, -0.2, 0.5, 1.0])
    moved = np.vstack([APPLIED, [0, 0, 0, 1]]) @ np.r_[ROTATION @ corner[:3] + OFFSET, 1.0]
    assert np.asarray(scene.cloud_to_truth) @ np.linalg.inv(np.vstack([APPLIED, [0, 0, 0, 1]])) @ moved == pytest.approx(corner, abs=1e-6)


def test_a_capture_scene_without_a_metric_scale_gets_no_traits_truth(tmp_path, synth_scene, capture_cache):
    """The truth is in metres: relative units cannot be scored against it (no traits row, not an error row)."""
    _processed(tmp_path / "capture_runs" / "near-random-images-s101", synth_scene, 1.0, metric=False)
    scene = _scene(tmp_path, "near-random-images", 101)
    assert scene.traits_truth is None and scene.capture_score["scale_error"] is None


@pytest.mark.parametrize("scale", [1.0, 1.05])
def test_the_traits_of_a_capture_scene_are_scored_at_the_marker_scale(tmp_path, synth_scene, capture_cache, scale):
    """A processed world 5 % too large (the marker's scale 5 % off) must score 5 % height and diameter errors, with
    every fruit still matched: traits scored at the Umeyama similarity's scale would read 0 %, and traits matched
    in the processed frame without the similarity would match nothing."""
    processed = _processed(tmp_path / "capture_runs" / "marker-down20-s301", synth_scene, scale)
    scene = _scene(tmp_path)
    assert scene.capture_score["scale_error"] == pytest.approx(scale - 1.0)
    traits = traits_row(processed / "cloud.ply", scene, tmp_path / "work")
    assert "error" not in traits, traits
    truth = json.loads((synth_scene / "traits_truth.json").read_text())
    assert traits["true_count"] == len(truth["fruit"]) and traits["matched"] >= traits["true_count"] - 1
    # the traits' own error on the true surface: 0.1 % in height (the top of 40k points), none in diameter
    assert traits["height_error"] == pytest.approx(scale - 1.0, abs=0.003)
    assert traits["median_equatorial_diameter_error"] == pytest.approx(scale - 1.0, abs=0.003)
    assert traits["height_m"] == pytest.approx(scale * truth["plant_height"], rel=0.003)


def test_the_chain_traits_table_names_the_issue_26_bounds_a_run_misses():
    traits = {"true_count": 8, "found_count": 10, "matched": 7, "median_equatorial_diameter_error": 0.05,
              "median_polar_diameter_error": 0.07, "height_error": 0.03}
    assert chain_traits_misses(traits, 0.004) == ["count", "height"]
    assert chain_traits_misses(dict(traits, found_count=9, height_error=0.01), -0.012) == ["scale"]
    assert chain_traits_misses(dict(traits, found_count=7, height_error=0.01), 0.0) == []
    row = {"scene": "capture-marker-down20-s301", "iterations": 900, "capture": {"scale_error": -0.012}, "traits": traits,
           "image_metrics": {"psnr": 21.5, "psnr_plant": 18.25}}
    line = chain_traits_table([row]).splitlines()[2]
    assert "| 8 / 10 / 7 |" in line and "5.0 % / 7.0 %" in line and "| 3.0 % |" in line and "-1.2 %" in line
    assert line.endswith("| count, height, scale |")
    assert chain_traits_table([dict(row, traits={"error": "InputError: no fruit"})]).splitlines()[2].endswith("| all (no traits) |")


def test_a_condition_seed_must_belong_to_a_split():
    release = capture_conditions.SPLITS["release"][0]
    assert capture_conditions.split_of(301) == "tuning" and capture_conditions.split_of(release) == "release"
    with pytest.raises(InputError, match="seed 7 is in no capture-condition split"):
        capture_conditions.split_of(7)
