"""TomatoDataManager: multiscale cameras, pixel pool, loss weights and batch contents."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from PIL import Image

from nerfstudio.data.datamanagers.base_datamanager import VanillaDataManager
from tests.data.conftest import build_datamanager
from tests.data.data_scene_factory import SPHERE_CENTRE, SPHERE_RADIUS, to_normalised_frame

SCALES = (1, 2, 4, 8)


def test_cameras_at_each_scale_have_scaled_intrinsics_and_sizes(rgba_sphere_dm):
    dm = rgba_sphere_dm
    base = dm.train_dataset.cameras
    cams = dm.train_multiscale_cameras
    n = len(base)
    assert len(cams) == n * len(SCALES)
    for k, s in enumerate(SCALES):
        block = slice(k * n, (k + 1) * n)
        torch.testing.assert_close(cams.fx[block], base.fx / s)
        torch.testing.assert_close(cams.fy[block], base.fy / s)
        torch.testing.assert_close(cams.cx[block], base.cx / s)
        torch.testing.assert_close(cams.cy[block], base.cy / s)
        assert torch.equal(cams.width[block], base.width // s)
        assert torch.equal(cams.height[block], base.height // s)
        torch.testing.assert_close(cams.camera_to_worlds[block], base.camera_to_worlds)
        # the pool's blocks have the same sizes as their cameras
        assert torch.equal(dm.train_pool.widths[block], (base.width // s).view(-1))
        assert torch.equal(dm.train_pool.heights[block], (base.height // s).view(-1))
    assert dm.train_pool.num_pixels == sum(int((base.width // s * (base.height // s)).sum()) for s in SCALES)


def test_loss_weights_are_area_with_pool_mean_one(rgba_sphere_dm):
    dm = rgba_sphere_dm
    pool = dm.train_pool
    weights = pool.block_loss_weights
    counts = (pool.offsets[1:] - pool.offsets[:-1]).double()
    assert float((weights.double() * counts).sum() / counts.sum()) == pytest.approx(1.0, abs=1e-6)
    ratio = weights / pool.block_scales.float() ** 2
    assert torch.allclose(ratio, ratio[0].expand_as(ratio), rtol=1e-6)
    _, batch = dm.next_train(0)
    per_area = batch["loss_weight"][:, 0] / batch["scale"].float() ** 2
    assert torch.allclose(per_area, ratio[0].expand_as(per_area), rtol=1e-6)
    assert set(batch["scale"].unique().tolist()) <= set(SCALES)


def test_batch_keys_shapes_and_uniform_sampling(rgba_sphere_dm):
    dm = rgba_sphere_dm
    dm.train_pixel_sampler.num_rays_per_batch = 8192
    try:
        ray_bundle, batch = dm.next_train(0)
    finally:
        dm.train_pixel_sampler.num_rays_per_batch = dm.config.train_num_rays_per_batch
    n = 8192
    assert set(batch) == {"image", "mask", "loss_weight", "scale", "indices"}
    assert batch["image"].shape == (n, 4)  # RGBA scene: straight alpha as nerfstudio keeps it
    assert batch["mask"].shape == (n, 1) and batch["loss_weight"].shape == (n, 1)
    assert batch["scale"].shape == (n,) and batch["indices"].shape == (n, 3)
    assert set(batch["mask"].unique().tolist()) == {0.0, 1.0}  # plant AND background rays
    # uniform over the pool, not only inside the masks
    pool_fraction = dm.train_pool.masks.float().mean().item()
    assert batch["mask"].mean().item() == pytest.approx(pool_fraction, abs=0.03)
    assert pool_fraction < 0.5
    # scales drawn in proportion to their pixel counts (1/s^2)
    expected = torch.tensor([1 / s**2 for s in SCALES])
    expected = expected / expected.sum()
    observed = torch.tensor([(batch["scale"] == s).float().mean().item() for s in SCALES])
    assert torch.allclose(observed, expected, atol=0.03)
    assert ray_bundle.shape == (n,)
    # camera indices of the rays are training-image indices, the batch's index the multiscale camera
    n_images = len(dm.train_dataset)
    assert torch.equal(ray_bundle.camera_indices[:, 0], batch["indices"][:, 0] % n_images)


def test_pixel_area_reflects_the_scale(rgba_sphere_dm):
    ray_bundle, batch = rgba_sphere_dm.next_train(0)
    area = ray_bundle.pixel_area[:, 0]
    base = area[batch["scale"] == 1].median()
    for s in (2, 4):
        assert area[batch["scale"] == s].median() / base == pytest.approx(s**2, rel=0.1)


def _area_downscale_reference(rgba: np.ndarray, s: int) -> np.ndarray:
    h, w = rgba.shape[0] // s, rgba.shape[1] // s
    x = rgba[: h * s, : w * s].astype(np.float64) / 255.0
    premultiplied = np.concatenate([x[..., :3] * x[..., 3:], x[..., 3:]], -1)
    mean = premultiplied.reshape(h, s, w, s, 4).mean(axis=(1, 3))
    alpha = mean[..., 3:]
    rgb = np.where(alpha > 1e-6, mean[..., :3] / np.maximum(alpha, 1e-6), 0.0)
    return np.concatenate([rgb, alpha], -1)


def test_batch_colours_and_masks_match_downscaled_images(rgba_sphere_dm, rgba_sphere_scene):
    dm = rgba_sphere_dm
    _, batch = dm.next_train(0)
    n_images = len(dm.train_dataset)
    files = dm.train_dataset.image_filenames
    cache = {}
    for (camera, y, x), colour, mask, s in zip(
        batch["indices"].tolist(), batch["image"], batch["mask"][:, 0], batch["scale"].tolist()
    ):
        image_index = camera % n_images
        assert camera // n_images == SCALES.index(s)
        key = (image_index, s)
        if key not in cache:
            cache[key] = _area_downscale_reference(np.asarray(Image.open(files[image_index]).convert("RGBA")), s)
        expected = cache[key][y, x]
        assert np.abs(colour.numpy() - expected[: colour.shape[0]]).max() < 2.5 / 255
        full_mask = np.asarray(Image.open(files[image_index]))[..., 3] > 127
        block = full_mask[y * s : (y + 1) * s, x * s : (x + 1) * s]
        assert bool(mask) == (block.mean() >= 0.5)


def test_masked_rays_hit_the_sphere(masked_sphere_dm):
    """Geometry check of the (camera, y, x) -> ray mapping: plant rays pass through the sphere, others miss it."""
    dm = masked_sphere_dm
    dm.train_pixel_sampler.num_rays_per_batch = 4096
    try:
        ray_bundle, batch = dm.next_train(0)
    finally:
        dm.train_pixel_sampler.num_rays_per_batch = dm.config.train_num_rays_per_batch
    outputs = dm.train_dataparser_outputs
    centre = to_normalised_frame(SPHERE_CENTRE[None], outputs)[0]
    radius = SPHERE_RADIUS * outputs.dataparser_scale
    offset = centre - ray_bundle.origins
    along = (offset * ray_bundle.directions).sum(-1, keepdim=True)
    distance = torch.linalg.norm(offset - along * ray_bundle.directions, dim=-1)
    mask = batch["mask"][:, 0].bool()
    # a pixel's footprint at the sphere: sqrt(pixel_area) x distance (tolerance for majority-vote edges)
    slack = 0.75 * torch.sqrt(ray_bundle.pixel_area[:, 0]) * along[:, 0] * batch["scale"].float().sqrt()
    assert mask.any() and (~mask).any()
    assert ((distance[mask] <= radius + slack[mask]).float().mean()) > 0.98
    assert ((distance[~mask] >= radius - slack[~mask]).float().mean()) > 0.98
    assert batch["image"].shape[1] == 3  # opaque RGB images with mask files


def test_exporter_style_rays_per_batch(masked_sphere_dm):
    dm = masked_sphere_dm
    assert isinstance(dm, VanillaDataManager) and dm.train_pixel_sampler is not None
    dm.train_pixel_sampler.num_rays_per_batch = 777
    try:
        ray_bundle, batch = dm.next_train(0)
    finally:
        dm.train_pixel_sampler.num_rays_per_batch = dm.config.train_num_rays_per_batch
    assert ray_bundle.shape == (777,)
    assert all(value.shape[0] == 777 for value in batch.values())
    eval_rays, eval_batch = dm.next_eval(0)
    assert eval_rays.shape == (dm.config.eval_num_rays_per_batch,) and "loss_weight" in eval_batch


def test_full_eval_image_carries_the_alpha_mask(rgba_sphere_dm):
    camera, batch = rgba_sphere_dm.next_eval_image(0)
    assert batch["mask"].shape == (int(camera.height), int(camera.width), 1)
    expected = batch["image"][..., 3:] > 0.5  # nerfstudio keeps RGBA here: the mask is its alpha > 0.5
    assert torch.equal(batch["mask"].bool(), expected)


def test_single_scale_mode(masked_sphere_scene):
    dm = build_datamanager(masked_sphere_scene, multiscale=False, plant_box_source="none")
    assert dm.scales == (1,)
    assert len(dm.train_multiscale_cameras) == len(dm.train_dataset)
    _, batch = dm.next_train(0)
    assert torch.all(batch["scale"] == 1)
    assert torch.all(batch["loss_weight"] == 1.0)
    assert dm.scene_model.plant_box is None
    assert dm.scene_model.plant_box_source == "none"


def test_lego_scene_batches(lego32_scene):
    dm = build_datamanager(lego32_scene)
    meta = json.loads((lego32_scene / "transforms.json").read_text())
    assert torch.allclose(dm.train_multiscale_cameras.fx[-1], torch.tensor([meta["fl_x"] / 8]))
    _, batch = dm.next_train(0)
    assert batch["image"].shape == (1024, 4)
    assert set(batch["mask"].unique().tolist()) == {0.0, 1.0}
    assert dm.scene_model.has_masks is True


@pytest.mark.parametrize("exponent", [0.0, 1.0, 2.0, 4.0])
def test_scale_loss_exponent_sets_each_scales_share_of_the_loss(exponent):
    from tomato_nerf.data.pixel_pool import build_pixel_pool

    scales = (1, 2, 4, 8)
    views = [(torch.zeros((64, 48, 3), dtype=torch.uint8), None) for _ in range(3)]
    pool = build_pixel_pool(views, [64] * 3, [48] * 3, scales, loss_exponent=exponent)
    weights, counts = pool.block_loss_weights.double(), (pool.offsets[1:] - pool.offsets[:-1]).double()
    assert torch.isfinite(weights).all() and float((weights * counts).sum() / counts.sum()) == pytest.approx(1.0)
    share = {s: float((weights * counts)[pool.block_scales == s].sum() / (weights * counts).sum()) for s in scales}
    pixels = {s: float(counts[pool.block_scales == s].sum() / counts.sum()) for s in scales}
    expected = {s: pixels[s] * s**exponent / sum(pixels[t] * t**exponent for t in scales) for s in scales}
    assert share == pytest.approx(expected, rel=1e-6)
    if exponent == 0.0:  # every pixel alike: full resolution holds 3/4 of the pixels, so 3/4 of the loss
        assert share[1] == pytest.approx(pixels[1]) and share[1] > 0.74
    if exponent == 2.0:  # Mip-NeRF: every scale the same total weight
        assert share == pytest.approx({s: 0.25 for s in scales}, rel=1e-6)


@pytest.mark.parametrize("exponent", [-1.0, float("nan"), 9.0])
def test_a_bad_scale_loss_exponent_is_one_clear_line(rgba_sphere_scene, exponent):
    from tomato_nerf.errors import InputError

    with pytest.raises(InputError, match="scale-loss-exponent"):
        build_datamanager(rgba_sphere_scene, scale_loss_exponent=exponent)
