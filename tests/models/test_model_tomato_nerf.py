"""tomato-nerf end to end: which parts a scene switches on, every active loss going down, and a real
`ns-train` -> `ns-export pointcloud` whose cloud lies on the true surface of the synthetic plant."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.models.model_training import build_pipeline, descend_on_term, ns_eval, ns_train, run_ns, train_steps

MESH_MEDIAN_BOUND = 0.06
"""Median distance of the Poisson mesh's vertices to the true surface, as a fraction of the plant height (measured
2.4% on the 32 px scene after 120 steps: a 2.5x margin)."""
LOSSES_WITH_MASKS = {"rgb_loss", "silhouette_loss", "density_loss", "smoothness_loss", "interlevel_loss"}


def _scene_without_masks(scene: Path, out: Path) -> Path:
    """The same views with the mask paths removed from transforms.json (the images folder linked, not copied)."""
    meta = json.loads((scene / "transforms.json").read_text())
    for frame in meta["frames"]:
        frame.pop("mask_path", None)
    meta.pop("mask_path", None)
    out.mkdir(parents=True, exist_ok=True)
    (out / "images").symlink_to((scene / "images").resolve(), target_is_directory=True)
    (out / "transforms.json").write_text(json.dumps(meta))
    return out


@pytest.fixture(scope="module")
def warm_pipeline(tiny_plant_scene):
    """tomato-nerf-fast after 40 steps on the 32 px scene (past the proposal warm-up's start)."""
    torch.manual_seed(0)
    pipeline = build_pipeline("tomato-nerf-fast", tiny_plant_scene, 512)
    history = train_steps(pipeline, 40, lr=1e-2)
    return pipeline, history


def test_masked_scene_switches_on_plant_box_background_field_and_silhouette(warm_pipeline):
    pipeline, history = warm_pipeline
    model = pipeline.model
    assert model.uses_plant_box and model.background_field is not None
    assert set(history[0]) == LOSSES_WITH_MASKS  # no SfM depth in the synthetic scene: no depth term
    box = model.scene_model.plant_scene_box().aabb
    assert bool(((box[1] - box[0]) > 0).all())


def test_scene_without_masks_falls_back_to_contraction_and_drops_the_silhouette(tiny_plant_scene, tmp_path):
    pipeline = build_pipeline("tomato-nerf-fast", _scene_without_masks(tiny_plant_scene, tmp_path / "nomask"), 64)
    assert not pipeline.model.uses_plant_box and pipeline.model.background_field is None
    losses = train_steps(pipeline, 1, lr=1e-3)[0]
    assert "silhouette_loss" not in losses and "rgb_loss" in losses


def test_distortion_loss_is_off_by_default_and_a_finite_term_when_asked_for(tiny_plant_scene, tmp_path):
    scene = _scene_without_masks(tiny_plant_scene, tmp_path / "nomask")
    default = train_steps(build_pipeline("tomato-nerf-fast", scene, 64), 1, lr=1e-3)[0]
    asked = train_steps(build_pipeline("tomato-nerf-fast", scene, 64, distortion_loss_mult=0.002), 1, lr=1e-3)[0]
    assert "distortion_loss" not in default
    assert np.isfinite(asked["distortion_loss"]) and asked["distortion_loss"] >= 0.0


def test_short_training_lowers_the_photometric_and_silhouette_losses(warm_pipeline):
    _, history = warm_pipeline
    for key, factor in (("rgb_loss", 0.5), ("silhouette_loss", 0.9)):  # measured after 40 steps: 0.1x, 0.74x
        first, last = np.mean([h[key] for h in history[:5]]), np.mean([h[key] for h in history[-5:]])
        assert last < factor * first, (key, first, last)


@pytest.mark.parametrize("term", sorted(LOSSES_WITH_MASKS))
def test_every_active_loss_goes_down_when_trained_on(warm_pipeline, term):
    """Regularisers start near 0 on an empty field and grow as geometry forms, so "lowered" is measured where it
    means something: from the trained state, a few steps on that term alone (same rays, same random points)."""
    pipeline, _ = warm_pipeline
    model = pipeline.model
    saved = {k: v.clone() for k, v in model.state_dict().items()}
    torch.manual_seed(1)
    ray_bundle, batch = pipeline.datamanager.next_train(40)
    try:
        values = descend_on_term(model, ray_bundle, batch, term, steps=6, lr=1e-3)
        assert np.isfinite(values).all() and values[-1] < values[0], (term, values)
    finally:
        model.load_state_dict(saved)


@pytest.fixture(scope="module")
def trained_tomato_nerf(tiny_plant_scene, tmp_path_factory) -> Path:
    """A real `ns-train tomato-nerf-fast` run on the 32 px scene (CPU); returns its config.yml."""
    return ns_train(
        "tomato-nerf-fast", tiny_plant_scene, tmp_path_factory.mktemp("tomato_nerf_run"), 120,
        "--pipeline.datamanager.train-num-rays-per-batch", "1024",
    )


@pytest.mark.slow
def test_ns_export_pointcloud_lies_on_the_true_surface_and_holds_no_background(trained_tomato_nerf, tiny_plant_scene, tmp_path):
    run_ns(
        "ns-export", "pointcloud", "--load-config", str(trained_tomato_nerf), "--output-dir", str(tmp_path),
        "--num-points", "5000", "--save-world-frame", "True",
    )
    import open3d as o3d
    from scipy.spatial import cKDTree

    from tomato_nerf.synth import SceneInfo

    info = SceneInfo.load(tiny_plant_scene)
    points = np.asarray(o3d.io.read_point_cloud(str(tmp_path / "point_cloud.ply")).points)
    truth = np.asarray(o3d.io.read_point_cloud(str(tiny_plant_scene / "gt_points.ply")).points)
    assert len(points) >= 2500
    distance, _ = cKDTree(truth).query(points)
    # 32 px scene, 120 steps: most points within 5% of the plant's height (measured after 250 steps: median 1.3%)
    assert np.median(distance) < 0.05 * info.plant_height, np.median(distance) / info.plant_height
    # no background: (almost) nothing outside the plant's bounding box grown by 10% of its height
    margin = 0.1 * info.plant_height
    outside = np.any((points < np.asarray(info.bbox_min) - margin) | (points > np.asarray(info.bbox_max) + margin), axis=1)
    assert outside.mean() < 0.02, outside.mean()


@pytest.mark.slow
def test_ns_eval_reports_metrics_averaged_over_the_four_scales(trained_tomato_nerf, tmp_path):
    """The mean over the 4 scales, a PSNR that 120 steps reach with margin, and the plant and the background
    scored apart with the right masks. The full image's MSE is the pixel-weighted mean of the two regions', so
    its PSNR lies between theirs; the plant, the harder region, scores well below the backdrop at the two finer
    scales: swapped plant and background masks swap the two and fail, both regions scored on the whole image fail.
    Measured on the 32 px scene after 120 steps (ns-train's seed): PSNR 25.3 dB; plant / full / background
    19.5 / 23.2 / 24.3 dB at 1x, 22.4 / 25.2 / 26.1 dB at 2x; plant 23.1 dB over the scales."""
    metrics = ns_eval(trained_tomato_nerf, tmp_path / "eval.json")
    assert {"psnr_1x", "psnr_2x", "psnr_4x", "psnr_8x"} <= set(metrics)
    per_scale = [metrics[f"psnr_{s}x"] for s in (1, 2, 4, 8)]
    assert metrics["psnr"] == pytest.approx(np.mean(per_scale), rel=1e-4) and metrics["psnr"] > 20.0, metrics["psnr"]
    # the plant and the background scored apart at every scale (the scene has masks), beside the full image
    for region in ("plant", "background"):
        assert {f"psnr_{region}_{s}x" for s in (1, 2, 4, 8)} <= set(metrics)
        assert f"ssim_{region}" in metrics and f"lpips_{region}_1x" in metrics
    for scale in (1, 2):
        plant, full, background = (metrics[f"psnr{region}_{scale}x"] for region in ("_plant", "", "_background"))
        assert plant + 2.0 < background and plant < full < background, (scale, plant, full, background)
    assert metrics["psnr_plant"] > 18.0, metrics["psnr_plant"]


@pytest.mark.slow
def test_ns_export_poisson_meshes_the_plant_with_the_models_own_normals(trained_tomato_nerf, tiny_plant_scene, tmp_path):
    """The mesh lies on the plant: catches normals that point the wrong way (Poisson then wraps the air around the
    plant) or a mesh in another frame, which a face count alone lets through."""
    run_ns(
        "ns-export", "poisson", "--load-config", str(trained_tomato_nerf), "--output-dir", str(tmp_path),
        "--num-points", "5000", "--texture-method", "point_cloud",
    )
    import json

    import open3d as o3d
    import trimesh
    from scipy.spatial import cKDTree

    from tomato_nerf.synth import SceneInfo

    mesh = trimesh.load(tmp_path / "poisson_mesh.ply", force="mesh")
    assert len(mesh.faces) > 1000 and np.isfinite(mesh.vertices).all()
    # ns-export poisson writes in the dataparser's frame: p -> s (R p + t), dataparser_transforms.json
    frame = json.loads((trained_tomato_nerf.parent / "dataparser_transforms.json").read_text())
    transform, scale = np.asarray(frame["transform"]), float(frame["scale"])
    truth = np.asarray(o3d.io.read_point_cloud(str(tiny_plant_scene / "gt_points.ply")).points)
    truth = (truth @ transform[:3, :3].T + transform[:3, 3]) * scale
    distance, _ = cKDTree(truth).query(np.asarray(mesh.vertices))
    height = scale * SceneInfo.load(tiny_plant_scene).plant_height
    assert np.median(distance) < MESH_MEDIAN_BOUND * height, np.median(distance) / height


def test_eval_normals_on_opaque_rays_equal_the_full_autograd_pass_and_are_zero_elsewhere(warm_pipeline):
    """The normals pass runs on rays with plant opacity >= normals_min_accumulation only: there it must equal
    normalize(sum_i w_i n_i) from the field's normals on every sample (the reference), elsewhere the shader's 0."""
    from nerfstudio.field_components.field_heads import FieldHeadNames

    from tomato_nerf.model_components.rendering import render_weights

    pipeline, _ = warm_pipeline
    model = pipeline.model
    model.eval()
    try:
        torch.manual_seed(3)
        ray_bundle, _ = pipeline.datamanager.next_train(0)
        ray_bundle = model.collider(ray_bundle)  # the near / far bounds model.forward sets
        outputs = model.get_outputs(ray_bundle)
        ray_samples, _, _ = model.proposal_sampler(ray_bundle, density_fns=model.density_fns)  # deterministic in eval
        full = model.field(ray_samples, compute_normals=True)
        weights = render_weights(full[FieldHeadNames.DENSITY], ray_samples.deltas).detach()
        reference = model.normals_shader(model.renderer_normals(normals=full[FieldHeadNames.NORMALS], weights=weights))
    finally:
        model.train()
    opaque = outputs["accumulation"][..., 0] >= model.config.normals_min_accumulation
    assert 0 < int(opaque.sum()) < len(opaque)  # both kinds of rays in the batch
    torch.testing.assert_close(outputs["normals"][opaque], reference[opaque], atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(outputs["normals"][~opaque], torch.full_like(outputs["normals"][~opaque], 0.5))


def test_export_rays_all_cross_the_plant_box(tiny_plant_scene):
    """ns-export draws training rays outside training (test mode): only full-resolution rays through the plant box
    (the others cannot give a plant point), as many as asked; in training every pixel at every scale stays in the
    draw (the background is trained too)."""
    from nerfstudio.utils.math import intersect_aabb

    from tomato_nerf.data.multiscale_datamanager import TomatoDataManagerConfig, store_scene_model

    config = TomatoDataManagerConfig(data=tiny_plant_scene, train_num_rays_per_batch=512)
    store_scene_model(config)
    box = config.scene_model.plant_scene_box().aabb.flatten()

    def crossing(rays) -> torch.Tensor:
        t_min, _ = intersect_aabb(rays.origins.reshape(-1, 3), rays.directions.reshape(-1, 3), box)
        return t_min < 1e10

    torch.manual_seed(0)
    exporting = config.setup(device="cpu", test_mode="test")  # ns-export loads the pipeline in test mode
    rays, batch = exporting.next_train(0)
    assert len(rays) == 512 and bool(crossing(rays).all()) and len(batch["indices"]) == 512
    assert bool((batch["scale"] == 1).all())  # full-resolution pixels only: a coarse pixel's surface is blurred
    training = config.setup(device="cpu", test_mode="val")
    rays, batch = training.next_train(0)
    # the training draw includes rays past the box (~9 % on this 32 px scene) and coarser scales
    assert float(crossing(rays).float().mean()) < 0.97 and bool((batch["scale"] > 1).any())
