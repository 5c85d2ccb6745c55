"""Plant masks (ExG + red index, Otsu), user-mask validation, multiscale copies, the contact sheet."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tests.capture.capture_synthetic import mask_iou, plant_photo
from tomato_nerf.capture.masks import (
    chromatic_indices,
    contact_sheet,
    keep_largest_components,
    match_user_masks,
    plant_mask,
    refine_edges,
    user_mask,
)
from tomato_nerf.capture.pyramid import write_pyramid
from tomato_nerf.errors import InputError


@pytest.mark.parametrize("seed", range(6))
def test_plant_mask_matches_the_true_mask(seed: int):
    image, truth = plant_photo(seed)
    predicted = plant_mask(image)
    assert predicted.shape == truth.shape and predicted.dtype == bool
    assert mask_iou(predicted, truth) > 0.9


def test_plant_mask_of_a_plain_background_is_nearly_empty():
    rng = np.random.default_rng(0)
    grey = np.clip(0.5 + rng.normal(0, 0.03, (96, 128, 1)) + rng.normal(0, 0.01, (96, 128, 3)), 0, 1)
    assert plant_mask(grey).mean() < 0.01


def test_chromatic_indices_of_pure_colours():
    colours = np.array([[[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.5, 0.5, 0.5]]])
    exg, exr, brightness = chromatic_indices(colours)
    np.testing.assert_allclose(exg[0], [2.0, -1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(exr[0], [-1.0, 1.4, 0.4 / 3], atol=1e-6)
    np.testing.assert_allclose(brightness[0], [1 / 3, 1 / 3, 0.5], atol=1e-6)


def test_keep_largest_components_drops_specks():
    mask = np.zeros((50, 50), dtype=bool)
    mask[5:30, 5:30] = True  # 625 px
    mask[40:42, 40:42] = True  # 4 px speck
    mask[35:45, 5:15] = True  # 100 px: 16 % of the largest, kept
    kept = keep_largest_components(mask, keep_ratio=0.05)
    assert kept[10, 10] and kept[40, 10] and not kept[41, 41]


def test_iou():
    a = np.zeros((4, 4), dtype=bool)
    b = a.copy()
    a[:2] = True
    b[1:3] = True
    assert mask_iou(a, b) == pytest.approx(4 / 12)
    assert mask_iou(np.zeros(3, bool), np.zeros(3, bool)) == 1.0


def _save(path: Path, array: np.ndarray) -> Path:
    Image.fromarray(array).save(path)
    return path


def test_user_masks_are_validated(tmp_path: Path):
    good = _save(tmp_path / "a.png", np.full((20, 30), 255, np.uint8))
    assert user_mask(good, (30, 20), (15, 10)).shape == (10, 15)
    binary = _save(tmp_path / "b.png", np.eye(20, 30, dtype=np.uint8))
    assert user_mask(binary, (30, 20), (30, 20)).sum() == 20
    wrong_size = _save(tmp_path / "c.png", np.zeros((21, 30), np.uint8))
    with pytest.raises(InputError, match="mask is 30x21 but its image is 30x20"):
        user_mask(wrong_size, (30, 20), (15, 10))
    rgb = _save(tmp_path / "d.png", np.zeros((20, 30, 3), np.uint8))
    with pytest.raises(InputError, match="single-channel"):
        user_mask(rgb, (30, 20), (30, 20))


def test_user_masks_are_matched_by_name_then_order(tmp_path: Path):
    folder = tmp_path / "masks"
    folder.mkdir()
    for name in ("IMG_2.png", "IMG_1.png"):
        _save(folder / name, np.zeros((4, 4), np.uint8))
    frames = ["frame_00001.png", "frame_00002.png"]
    by_name = match_user_masks(folder, ["IMG_1.jpg", "IMG_2.jpg"], frames, 2)
    assert by_name == {"frame_00001.png": folder / "IMG_1.png", "frame_00002.png": folder / "IMG_2.png"}
    by_order = match_user_masks(folder, ["a.jpg", "b.jpg"], frames, 2)
    assert by_order == {"frame_00001.png": folder / "IMG_1.png", "frame_00002.png": folder / "IMG_2.png"}
    with pytest.raises(InputError, match="2 masks for 3 images"):
        match_user_masks(folder, ["a.jpg", "b.jpg"], frames, 3)
    with pytest.raises(InputError, match="does not exist"):
        match_user_masks(tmp_path / "nope", ["a.jpg"], frames[:1], 1)


def test_pyramid_files_are_block_means_and_mask_majorities(tmp_path: Path):
    """images_2 holds the mean of each 2 x 2 block (remainder cropped), masks_2 the majority (ties inside)."""
    (tmp_path / "images").mkdir()
    (tmp_path / "masks").mkdir()
    image = np.arange(5 * 7 * 3, dtype=np.uint8).reshape(5, 7, 3)
    _save(tmp_path / "images" / "f.png", image)
    mask = np.zeros((4, 4), dtype=np.uint8)
    mask[0, :2] = 255  # half of the top-left block
    mask[2, 2] = 255  # a quarter of the bottom-right block
    _save(tmp_path / "masks" / "f.png", mask)
    write_pyramid(tmp_path, ["f.png"], (2,), "images")
    write_pyramid(tmp_path, ["f.png"], (2,), "masks", is_mask=True)
    small = np.asarray(Image.open(tmp_path / "images_2" / "f.png"))
    assert small.shape == (2, 3, 3)
    assert small[1, 2, 0] == round(image[2:4, 4:6, 0].mean())
    np.testing.assert_array_equal(small, image[:4, :6].reshape(2, 2, 3, 2, 3).mean(axis=(1, 3)).round())
    small_mask = np.asarray(Image.open(tmp_path / "masks_2" / "f.png"))
    np.testing.assert_array_equal(small_mask, [[255, 0], [0, 0]])


def test_write_pyramid_keeps_names_and_floors_sizes(tmp_path: Path):
    (tmp_path / "images").mkdir()
    (tmp_path / "masks").mkdir()
    _save(tmp_path / "images" / "f.png", np.zeros((37, 50, 3), np.uint8))
    _save(tmp_path / "masks" / "f.png", np.full((37, 50), 255, np.uint8))
    write_pyramid(tmp_path, ["f.png"], (2, 4, 8), "images")
    write_pyramid(tmp_path, ["f.png"], (2, 4, 8), "masks", is_mask=True)
    for factor in (2, 4, 8):
        assert Image.open(tmp_path / f"images_{factor}" / "f.png").size == (50 // factor, 37 // factor)
        small = np.asarray(Image.open(tmp_path / f"masks_{factor}" / "f.png"))
        assert small.shape == (37 // factor, 50 // factor) and small.min() == 255


def test_contact_sheet_tiles_the_images():
    images = [plant_photo(s, (60, 80))[0] for s in range(5)]
    masks = [plant_mask(image) for image in images]
    sheet = contact_sheet(images, masks, columns=4, thumb=80)
    assert sheet.size == (4 * 84, 2 * 64)


def test_refine_edges_puts_the_edge_where_mixed_pixels_are_half_covered():
    plant, background = np.array([0.2, 0.6, 0.1]), np.array([0.8, 0.8, 0.8])
    coverage = np.clip(20.0 - np.arange(40), 0, 1)  # columns 0-19 plant; then mixed 0.7 / 0.3 below
    coverage[19], coverage[20] = 0.7, 0.3
    image = np.broadcast_to(coverage[None, :, None] * plant + (1 - coverage[None, :, None]) * background, (30, 40, 3))
    truth = np.broadcast_to(coverage[None, :] > 0.5, (30, 40))
    for last in (18, 20):  # a mask one pixel short of / past the true edge
        mask = np.zeros((30, 40), dtype=bool)
        mask[:, : last + 1] = True
        np.testing.assert_array_equal(refine_edges(image, mask), truth)
