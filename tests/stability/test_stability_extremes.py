"""The renderer, losses, fields and training at the extremes (issue 7): finite values AND finite gradients,
each next to the naive formula that breaks there (see :mod:`tests.stability.numerics`).
"""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.stability.numerics import (
    all_finite,
    assert_outputs_losses_grads_finite,
    model_loss_and_grads,
    naive_alpha,
    naive_bce,
    naive_weights_cancelling,
    naive_weights_clamped,
    naive_weights_cumprod,
    naive_weights_log,
    ray_bundle,
    rays_at_the_plant,
    reference_weights,
    scaled_scene,
    tiny_tomato_model,
    value_and_grad,
)
from tomato_nerf.model_components.losses import (
    accumulation_silhouette_loss,
    silhouette_loss,
    weighted_mse,
)
from tomato_nerf.model_components.rendering import TAU_MAX, optical_depth, render_weights, render_weights_and_transmittance


def ray(*samples):
    """One ray from (density, spacing) pairs: tensors [1, n, 1]."""
    densities = torch.tensor([s for s, _ in samples], dtype=torch.float32).view(1, -1, 1)
    deltas = torch.tensor([d for _, d in samples], dtype=torch.float32).view(1, -1, 1)
    return densities, deltas


def close_to_reference(weights, densities, deltas, rtol=1e-5, atol=1e-30):
    truth = reference_weights(densities, deltas)
    return bool(torch.all((weights.double() - truth).abs() <= rtol * truth.abs() + atol))


# ------------------------------------------------------------------------------------------ densities
def test_density_zero_keeps_the_gradient_that_lets_empty_space_fill():
    densities, deltas = ray(*[(0.0, 0.1)] * 8)
    weights, grad = value_and_grad(render_weights, densities, deltas)
    assert all_finite(weights, grad) and float(weights.sum()) == 0.0
    assert torch.all(grad > 0)  # d w_i / d sigma_i = delta * T_i > 0
    _, naive_grad = value_and_grad(naive_weights_clamped, densities, deltas)
    assert float(naive_grad.abs().sum()) == 0.0  # clamp(sigma * delta, 0, .) has no gradient at 0


def test_density_1e_minus_12_keeps_its_weight():
    densities, deltas = ray(*[(1e-12, 1e-3)] * 8)
    weights, grad = value_and_grad(render_weights, densities, deltas)
    assert all_finite(weights, grad) and close_to_reference(weights, densities, deltas)
    assert float(weights.min()) > 0.0
    assert float(naive_alpha(densities, deltas).abs().sum()) == 0.0  # 1 - exp(-1e-15) == 0 in float32


def test_density_1e10_opaque_sample_has_finite_gradients():
    densities, deltas = ray((1.0, 0.3), (1.0, 0.3), (1e10, 0.01), (1.0, 0.3))
    weights, grad = value_and_grad(render_weights, densities, deltas)
    assert all_finite(weights, grad) and close_to_reference(weights, densities, deltas)
    assert math.isclose(float(weights.sum()), 1.0, rel_tol=1e-6)
    _, naive_grad = value_and_grad(naive_weights_log, densities, deltas)
    assert torch.isnan(naive_grad).any()  # log(1 - alpha) = log(0)


# ------------------------------------------------------------------------------------------ spacings
def test_spacing_zero_with_an_infinite_density_is_not_nan():
    densities, deltas = ray((1.0, 0.3), (float("inf"), 0.0), (2.0, 0.3))
    weights, grad = value_and_grad(render_weights, densities, deltas)
    assert all_finite(weights, grad) and float(weights[0, 1]) == 0.0
    assert close_to_reference(weights, densities, deltas)
    assert torch.isnan(naive_weights_cumprod(densities, deltas)).any()  # inf * 0


def test_spacing_1e_minus_9_keeps_its_weight():
    densities, deltas = ray(*[(1.0, 1e-9)] * 16)
    weights, grad = value_and_grad(render_weights, densities, deltas)
    assert all_finite(weights, grad) and close_to_reference(weights, densities, deltas)
    assert float(weights.min()) > 0.0
    assert float(naive_weights_cumprod(densities, deltas).sum()) == 0.0


def test_spacing_1e6_after_a_thin_medium_keeps_the_weights_summing_to_at_most_one():
    densities, deltas = ray((1.0, 0.1), (1.0, 0.1), (1.0, 0.1), (100.0, 1e6))
    weights, grad = value_and_grad(render_weights, densities, deltas)
    assert all_finite(weights, grad) and close_to_reference(weights, densities, deltas)
    assert float(weights.sum()) <= 1.0 + 1e-6
    assert float(naive_weights_cancelling(densities, deltas).sum()) > 1.1  # cumsum - tau: T = 1 behind the medium
    _, naive_grad = value_and_grad(naive_weights_log, densities, deltas)
    assert torch.isnan(naive_grad).any()


@pytest.mark.parametrize("density", [0.0, 1e-12, 1e10])
@pytest.mark.parametrize("spacing", [0.0, 1e-9, 1e6])
def test_every_density_spacing_pair_matches_float64(density, spacing):
    """The full grid: ours agrees with the float64 reference everywhere (the naive failures are above)."""
    densities, deltas = ray((1.0, 0.3), (density, spacing), (2.0, 0.2), (density, spacing))
    weights, grad = value_and_grad(render_weights, densities, deltas)
    assert all_finite(weights, grad)
    assert close_to_reference(weights, densities, deltas, rtol=1e-5, atol=1e-7)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(st.sampled_from([0.0, 1e-12, 1e-6, 1.0, 1e3, 1e10, float("inf")]),
                       st.sampled_from([0.0, 1e-9, 1e-3, 1.0, 1e6])), min_size=1, max_size=32)
)
def test_weights_are_a_sub_probability_with_finite_gradients_for_any_mix(samples):
    densities, deltas = ray(*samples)
    (weights, transmittance) = render_weights_and_transmittance(densities, deltas)
    _, grad = value_and_grad(render_weights, densities, deltas)
    assert all_finite(weights, transmittance, grad)
    assert torch.all(weights >= 0) and float(weights.sum()) <= 1.0 + 1e-5
    assert torch.all(transmittance[..., 1:, :] <= transmittance[..., :-1, :])


# ------------------------------------------------------------------------------------------ near / far
@pytest.mark.parametrize("near, far", [(1.5, 1.5), (2.0, 1.0)], ids=["near==far", "near>far"])
def test_degenerate_ray_intervals_give_zero_weight_not_nan(near, far):
    from nerfstudio.model_components.ray_samplers import UniformSampler

    bundle = ray_bundle(torch.zeros(4, 3), torch.tensor([[1.0, 0.0, 0.0]] * 4),
                        nears=torch.full((4, 1), near), fars=torch.full((4, 1), far))
    samples = UniformSampler(num_samples=16, train_stratified=False)(bundle)
    densities = torch.full((4, 16, 1), 2e3)
    weights, grad = value_and_grad(render_weights, densities, samples.deltas)
    assert all_finite(weights, grad) and float(weights.abs().sum()) == 0.0
    naive = naive_weights_cumprod(densities, samples.deltas)
    if near == far:  # deltas are 0: fine for a finite density, NaN as soon as one overflowed to inf
        assert torch.isnan(naive_weights_cumprod(torch.full_like(densities, float("inf")), samples.deltas)).all()
        assert all_finite(render_weights(torch.full_like(densities, float("inf")), samples.deltas))
    else:  # negative deltas: 1 - exp(+125) = -inf
        assert not all_finite(naive)


def test_tiny_nerf_with_near_plane_beyond_far_plane_renders_finite():
    from nerfstudio.data.scene_box import SceneBox

    from tomato_nerf.models.tiny_nerf import TinyNeRFModelConfig

    model = TinyNeRFModelConfig(bounds="near-far", near_plane=2.0, far_plane=1.0, num_layers=2, layer_width=16,
                                num_samples=8).setup(scene_box=SceneBox(aabb=torch.tensor([[-1.0] * 3, [1.0] * 3])),
                                                     num_train_data=1)
    bundle = rays_at_the_plant(8)
    outputs = model(bundle)
    loss = model.get_loss_dict(outputs, {"image": torch.rand(8, 3)})["rgb_loss"]
    loss.backward()
    assert all_finite(outputs["rgb"], outputs["accumulation"], loss)
    assert all(all_finite(p.grad) for p in model.parameters() if p.grad is not None)
    assert float(outputs["accumulation"].sum()) == 0.0


def test_rays_that_miss_the_box_give_zero_accumulation_and_finite_gradients():
    model = tiny_tomato_model()
    origins = torch.tensor([[3.0, 5.0, 0.0], [3.0, 0.0, -4.0], [0.0, 0.0, 50.0], [1e6, 1e6, 1e6]])
    directions = torch.tensor([[-1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    bundle = ray_bundle(origins, directions)
    outputs, losses, grads = model_loss_and_grads(model, bundle, torch.rand(4, 3), torch.zeros(4, 1))
    assert_outputs_losses_grads_finite(outputs, losses, grads, needs_grads=("background_field",))
    assert float(outputs["accumulation"].abs().max()) == 0.0
    # naive: the raw slab intersection of a missing ray is an inverted interval (far < near) or lies behind
    # the camera (far < 0); sampling it as given means negative spacings
    collider = model.collider
    t = [(collider.scene_box.aabb[i] - origins) / (directions + 1e-6) for i in (0, 1)]
    raw_near = torch.minimum(t[0], t[1]).max(dim=-1).values
    raw_far = torch.maximum(t[0], t[1]).min(dim=-1).values
    assert torch.all((raw_far < raw_near) | (raw_far < 0))


# ------------------------------------------------------------------------------------------ samples per ray
def test_a_single_sample_per_ray():
    densities, deltas = torch.tensor([[[1e-3]], [[1.0]], [[1e10]]]), torch.full((3, 1, 1), 0.5)
    weights, grad = value_and_grad(render_weights, densities, deltas)
    assert all_finite(weights, grad) and close_to_reference(weights, densities, deltas)
    # NeRF's convention pads the last spacing with 1e10: one sample is then opaque whatever its density
    naive = naive_weights_cumprod(densities, torch.full_like(deltas, 1e10))
    assert float(naive[0]) == 1.0 and float(weights[0]) < 1e-3


def test_1024_samples_per_ray_faint_medium_then_a_wall():
    densities = torch.cat([torch.full((1, 1023, 1), 1e-2), torch.full((1, 1, 1), 1e9)], dim=1)
    deltas = torch.full((1, 1024, 1), 1e-2)
    weights, grad = value_and_grad(render_weights, densities, deltas)
    assert all_finite(weights, grad) and close_to_reference(weights, densities, deltas, rtol=1e-4)
    assert float(weights.sum()) <= 1.0 + 1e-6
    assert float(naive_weights_cancelling(densities, deltas).sum()) > 1.05  # the wall gets T = 1


# ------------------------------------------------------------------------------------------ silhouette BCE
def test_silhouette_bce_at_accumulation_exactly_zero_and_one():
    mask = torch.tensor([[1.0], [0.0], [0.0], [1.0]])
    accumulation = torch.tensor([[0.0], [1.0], [0.0], [1.0]], requires_grad=True)
    loss = accumulation_silhouette_loss(accumulation, mask)
    loss.backward()
    assert all_finite(loss, accumulation.grad)
    assert float(accumulation.grad[0]) < 0 and float(accumulation.grad[1]) > 0  # the wrong ones are pushed
    tau = torch.tensor([[0.0], [TAU_MAX]], requires_grad=True)
    loss = silhouette_loss(tau, mask[:2])
    loss.backward()
    assert all_finite(loss, tau.grad) and float(tau.grad[0]) < 0 and float(tau.grad[1]) > 0
    naive_accumulation = torch.tensor([[0.0], [1.0]], requires_grad=True)
    naive = naive_bce(naive_accumulation, mask[:2])
    naive.backward()
    assert math.isinf(float(naive)) and not all_finite(naive_accumulation.grad)


@pytest.mark.parametrize("plant", [0.0, 1.0], ids=["all-background", "all-plant"])
def test_all_background_and_all_plant_masks(plant):
    mask = torch.full((64, 1), plant)
    tau = torch.cat([torch.zeros(32, 1), torch.full((32, 1), TAU_MAX)]).requires_grad_(True)
    weight = torch.rand(64, 1) + 0.5
    loss = silhouette_loss(tau, mask, weight)
    loss.backward()
    assert all_finite(loss, tau.grad) and float(tau.grad.abs().sum()) > 0
    # a class-balanced BCE (each class normalised by its pixel count) divides 0 by 0 with one class absent
    accumulation = -torch.expm1(-tau.detach()).clamp(1e-6, 1 - 1e-6)
    plant_term = (mask * -torch.log(accumulation)).sum() / mask.sum()
    background_term = ((1 - mask) * -torch.log(1 - accumulation)).sum() / (1 - mask).sum()
    assert torch.isnan(plant_term + background_term)
    # and through the whole model
    model = tiny_tomato_model()
    outputs, losses, grads = model_loss_and_grads(model, rays_at_the_plant(64), torch.rand(64, 3), mask)
    assert_outputs_losses_grads_finite(outputs, losses, grads)


@pytest.mark.parametrize("level", [0.0, 1.0], ids=["all-black", "all-white"])
def test_all_black_and_all_white_images(level):
    from tomato_nerf.metrics import image_metrics

    model = tiny_tomato_model()
    image = torch.full((64, 3), level)
    outputs, losses, grads = model_loss_and_grads(model, rays_at_the_plant(64), image, torch.ones(64, 1))
    assert_outputs_losses_grads_finite(outputs, losses, grads)
    perfect = {**outputs, "rgb": image}
    psnr = model.get_metrics_dict(perfect, {"image": image})["psnr"]
    assert all_finite(psnr)
    picture = torch.full((1, 3, 32, 32), level)
    metrics = image_metrics(picture, picture)
    assert all(math.isfinite(v) for v in metrics.values()), metrics
    naive_psnr = -10.0 * torch.log10(torch.mean((image - image) ** 2))
    assert math.isinf(float(naive_psnr))


# ------------------------------------------------------------------------------------------ hash grid
def small_grid():
    from tomato_nerf.field_components.hash_encoding import CPUHashEncoding

    torch.manual_seed(0)
    grid = CPUHashEncoding(num_levels=4, min_res=4, max_res=64, log2_hashmap_size=8, init_scale=1.0)
    assert 0 < grid.num_dense < 4  # both dense (grid_sample) and hashed levels are exercised
    return grid


def test_hash_grid_on_the_box_faces_edges_and_corners():
    grid = small_grid()
    corners = torch.tensor([[x, y, z] for x in (0.0, 1.0) for y in (0.0, 1.0) for z in (0.0, 1.0)])
    faces = torch.tensor([[0.0, 0.3, 0.7], [1.0, 0.5, 0.5], [0.2, 1.0, 0.9], [0.4, 0.6, 0.0], [1.0, 1.0, 0.5]])
    positions = torch.cat([corners, faces]).requires_grad_(True)
    features = grid(positions)
    (features**2).sum().backward()
    assert all_finite(features, positions.grad, grid.table.grad)
    # a point just inside the face gives (almost) the same features: no jump at x = 1
    inside = grid(faces.clone().clamp(1e-6, 1 - 1e-6))
    assert torch.allclose(features[8:], inside, atol=1e-3)


def test_hash_grid_outside_the_box_is_clamped_not_extrapolated():
    grid = small_grid()
    outside = torch.tensor([[-1e-7, 0.5, 0.5], [1.0 + 1e-7, 0.5, 0.5], [-3.0, 0.5, 2.0], [1e30, -1e30, 0.5]])
    positions = outside.clone().requires_grad_(True)
    features = grid(positions)
    features.sum().backward()
    assert all_finite(features, positions.grad)
    assert torch.allclose(features, grid(outside.clamp(0.0, 1.0)))
    # naive: the hashed levels' trilinear weights without the clamp grow as |x|^3 and overflow
    _, naive = grid.corner_indices_and_weights(outside[3:])
    assert not all_finite(naive)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_nan_and_inf_positions_are_rejected_with_a_clear_error(bad):
    from tomato_nerf.fields.plant_field import PositionNormalizer

    grid = small_grid()
    positions = torch.rand(10, 3)
    positions[7, 1] = bad
    with pytest.raises(ValueError, match=r"1 of 10 positions are NaN or infinite"):
        grid(positions)
    with pytest.raises(ValueError, match=r"check the camera poses"):
        PositionNormalizer(torch.tensor([[-1.0] * 3, [1.0] * 3]))(positions)
    # naive: no check; NaN becomes a garbage table index or NaN features, silently
    if bad != bad:  # NaN
        naive = torch.nn.functional.grid_sample(
            grid.dense_grids[0], (positions * 2 - 1).view(1, -1, 1, 1, 3), align_corners=True
        )
        assert not all_finite(naive) or float(naive.view(grid.features_per_level, -1)[:, 7].abs().sum()) == 0.0


def test_a_nan_ray_through_the_model_is_rejected_not_propagated():
    model = tiny_tomato_model()
    bundle = rays_at_the_plant(8)
    bundle.origins[3, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN or infinite"):
        model(bundle)


# ------------------------------------------------------------------------------------------ precision, batch
@pytest.mark.parametrize("dtype", [torch.bfloat16, torch.float16], ids=["bfloat16", "float16"])
def test_autocast_on_the_cpu(dtype):
    model = tiny_tomato_model()
    with torch.autocast("cpu", dtype=dtype):
        outputs, losses, grads = model_loss_and_grads(model, rays_at_the_plant(512), torch.rand(512, 3),
                                                      (torch.rand(512, 1) > 0.5).float())
    assert_outputs_losses_grads_finite(outputs, losses, grads)
    # naive: sigma = exp(raw) and alpha = 1 - exp(-tau) computed in the autocast dtype
    raw = torch.tensor([15.0], dtype=dtype)
    if dtype == torch.float16:
        assert math.isinf(float(torch.exp(raw)))  # float16 max is 65504 < exp(15)
    else:
        assert float(naive_alpha(torch.tensor([1.0], dtype=dtype), torch.tensor([1e-3], dtype=dtype))) == 0.0
    assert float(-torch.expm1(-optical_depth(torch.tensor([[1.0]]), torch.tensor([[1e-3]])))) > 9e-4


@pytest.mark.parametrize("rays", [1, 65536])
def test_batch_sizes_1_and_65536(rays):
    model = tiny_tomato_model()
    mask = (torch.rand(rays, 1) > 0.5).float()
    outputs, losses, grads = model_loss_and_grads(model, rays_at_the_plant(rays), torch.rand(rays, 3), mask)
    assert_outputs_losses_grads_finite(outputs, losses, grads)
    assert outputs["rgb"].shape == (rays, 3)
    pred = torch.rand(rays, 3, requires_grad=True)
    weight = torch.zeros(rays, 1) if rays == 1 else torch.ones(rays, 1)
    loss = weighted_mse(pred, torch.rand(rays, 3), weight)
    loss.backward()
    assert all_finite(loss, pred.grad)
    if rays == 1:  # naive sum(w l) / sum(w): a lone ray of weight 0 gives 0 / 0
        assert torch.isnan(((pred.detach() ** 2) * weight).sum() / weight.sum())
    else:  # naive mean as sum / n in half precision: the sum of 65536 unit terms overflows float16
        assert math.isinf(float(torch.ones(rays, dtype=torch.float16).sum()))


# ------------------------------------------------------------------------------------------ scene scale
@pytest.fixture(scope="module")
def scene_scale_runs(tiny_plant_scene, tmp_path_factory):
    from tests.stability.training import train_briefly

    runs = {}
    for scale in (1.0, 1e-3, 1e3):
        scene = scaled_scene(tiny_plant_scene, tmp_path_factory.mktemp("scale") / "scene", scale)
        runs[scale] = train_briefly(scene, steps=16)
    return runs


@pytest.mark.parametrize("scale", [1e-3, 1e3], ids=["1mm", "1km"])
def test_scenes_scaled_to_1e_minus_3_and_1e3_metres_train_the_same(scale, scene_scale_runs):
    reference, run = scene_scale_runs[1.0], scene_scale_runs[scale]
    assert all(math.isfinite(v) for losses in run.losses for v in losses.values())
    assert run.psnr_after > run.psnr_before + 1.0  # it trains
    # the dataparser's normalisation makes the run independent of the unit: same losses, same box
    assert math.isclose(run.dataparser_scale * scale, reference.dataparser_scale, rel_tol=1e-5)
    assert torch.allclose(run.plant_box, reference.plant_box, atol=1e-4)
    assert torch.allclose(run.world_plant_box, reference.world_plant_box * scale, rtol=1e-4, atol=1e-6 * scale)
    assert math.isclose(run.losses[-1]["rgb_loss"], reference.losses[-1]["rgb_loss"], rel_tol=1e-2)


@pytest.mark.parametrize("scale", [1e-3, 1e3], ids=["1mm", "1km"])
def test_without_pose_normalisation_the_scaled_scene_falls_outside_the_model(scale, tiny_plant_scene, tmp_path):
    """The naive reading (poses as given): at 1 mm the cameras sit inside the near plane, at 1 km the plant
    is a speck in the scene box."""
    from nerfstudio.data.dataparsers.nerfstudio_dataparser import NerfstudioDataParserConfig

    scene = scaled_scene(tiny_plant_scene, tmp_path / "scene", scale)
    outputs = NerfstudioDataParserConfig(data=scene, auto_scale_poses=False, center_method="none",
                                         orientation_method="none").setup().get_dataparser_outputs("train")
    camera_distance = float(outputs.cameras.camera_to_worlds[:, :3, 3].norm(dim=-1).median())
    box_half_size = float((outputs.scene_box.aabb[1] - outputs.scene_box.aabb[0]).max() / 2)
    if scale < 1:
        assert camera_distance < 0.05  # TomatoNeRFModelConfig.near_plane: every sample lies past the plant
    else:
        assert camera_distance > 100 * box_half_size  # the cameras are far outside the box the model covers
