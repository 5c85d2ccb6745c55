"""Frames from a video (PyAV, every Nth, blur filter, cap) or an image folder; bad inputs; staging."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from skimage.filters import gaussian

from tomato_nerf.capture.frames import (
    cap_uniformly,
    drop_blurry,
    extract_video_frames,
    import_image_folder,
    sharpness,
)
from tomato_nerf.capture.output_folder import RECORD_NAME, check_output_dir
from tomato_nerf.errors import InputError


def _textured(seed: int, size=(48, 64)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (gaussian(rng.random((*size, 3)), sigma=1.0, channel_axis=-1) * 255).astype(np.uint8)


def _write_video(path: Path, frames) -> None:
    import av

    with av.open(str(path), mode="w") as container:
        stream = container.add_stream("libx264", rate=30)
        stream.height, stream.width = frames[0].shape[:2]
        stream.pix_fmt = "yuv444p"
        stream.options = {"crf": "0", "preset": "ultrafast"}
        for array in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(array, format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def _frame_mean(path: Path) -> float:
    return float(np.asarray(Image.open(path)).mean())


def test_video_keeps_every_nth_frame_in_order(tmp_path: Path):
    levels = np.linspace(20, 235, 23)
    frames = [np.clip(_textured(i).astype(float) * 0.2 + level, 0, 255).astype(np.uint8) for i, level in enumerate(levels)]
    video = tmp_path / "clip.mp4"
    _write_video(video, frames)
    result = extract_video_frames(video, tmp_path / "images", every=5, max_size=None)
    assert result.names == [f"frame_{i:05d}.png" for i in range(1, 6)]
    assert result.sources == [f"clip.mp4#{i}" for i in (0, 5, 10, 15, 20)]
    assert result.num_source_frames == 23 and result.size == (64, 48)
    means = [_frame_mean(tmp_path / "images" / name) for name in result.names]
    np.testing.assert_allclose(means, [np.asarray(frames[i]).mean() for i in (0, 5, 10, 15, 20)], atol=3)
    assert sorted(p.name for p in (tmp_path / "images").iterdir()) == result.names


def test_video_resize_blur_filter_and_cap(tmp_path: Path):
    frames = [_textured(i, (96, 128)) for i in range(12)]
    for i in (2, 6):  # two blurry frames among every 2nd one
        frames[i] = (gaussian(frames[i], sigma=3, channel_axis=-1) * 255).astype(np.uint8)
    video = tmp_path / "clip.mp4"
    _write_video(video, frames)
    result = extract_video_frames(video, tmp_path / "a", every=2, min_sharpness_ratio=0.5, max_size=64)
    assert result.dropped_blurry == 2 and result.size == (64, 48) and result.source_size == (128, 96)
    assert result.sources == [f"clip.mp4#{i}" for i in (0, 4, 8, 10)]
    capped = extract_video_frames(video, tmp_path / "b", every=1, max_frames=4, max_size=None)
    assert capped.sources == [f"clip.mp4#{i}" for i in (0, 4, 7, 11)]


def test_sharpness_and_selection_helpers():
    sharp = _textured(0)
    blurred = (gaussian(sharp, sigma=2, channel_axis=-1) * 255).astype(np.uint8)
    assert sharpness(sharp) > 5 * sharpness(blurred)
    np.testing.assert_array_equal(drop_blurry([10, 1, 9, 11], 0.5), [True, False, True, True])
    np.testing.assert_array_equal(cap_uniformly(10, 4), [0, 3, 6, 9])
    assert len(cap_uniformly(3, 10)) == 3


def test_missing_or_unreadable_video(tmp_path: Path):
    with pytest.raises(InputError, match="video file does not exist"):
        extract_video_frames(tmp_path / "none.mp4", tmp_path / "out")
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"this is not a video" * 100)
    with pytest.raises(InputError, match="cannot be read as a video"):
        extract_video_frames(junk, tmp_path / "out")
    with pytest.raises(InputError, match="is a folder"):
        extract_video_frames(tmp_path, tmp_path / "out")


def test_image_folder_bad_inputs(tmp_path: Path):
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.txt").write_text("no images here")
    with pytest.raises(InputError, match="holds no images"):
        import_image_folder(empty, tmp_path / "out")
    with pytest.raises(InputError, match="folder does not exist"):
        import_image_folder(tmp_path / "missing", tmp_path / "out")
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    Image.fromarray(_textured(0)).save(mixed / "a.png")
    Image.fromarray(_textured(1, (50, 64))).save(mixed / "b.jpg")
    with pytest.raises(InputError, match=r"images of different sizes: 64x48 \(1 images, e.g. a.png\), 64x50"):
        import_image_folder(mixed, tmp_path / "out")
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "a.png").write_bytes(b"not a png")
    with pytest.raises(InputError, match="cannot be read as an image"):
        import_image_folder(broken, tmp_path / "out")


def test_image_folder_is_copied_as_sorted_frames(tmp_path: Path):
    folder = tmp_path / "photos"
    folder.mkdir()
    for name, seed in (("IMG_3.jpg", 3), ("IMG_1.png", 1), ("IMG_2.png", 2)):
        Image.fromarray(_textured(seed)).save(folder / name)
    result = import_image_folder(folder, tmp_path / "images", max_size=32)
    assert result.sources == ["IMG_1.png", "IMG_2.png", "IMG_3.jpg"]
    assert result.size == (32, 24) and result.source_size == (64, 48)
    assert Image.open(tmp_path / "images" / "frame_00001.png").size == (32, 24)


def test_output_folder_holding_a_different_scene_is_refused(tmp_path: Path):
    source = {"kind": "video", "data": "/a.mp4"}
    check_output_dir(tmp_path / "new", source, overwrite=False)
    other = tmp_path / "other"
    other.mkdir()
    (other / "transforms.json").write_text("{}")
    with pytest.raises(InputError, match="already holds other files"):
        check_output_dir(other, source, overwrite=False)
    check_output_dir(other, source, overwrite=True)
    scene = tmp_path / "scene"
    scene.mkdir()
    (scene / RECORD_NAME).write_text(json.dumps({"source": {"kind": "video", "data": "/b.mp4"}}))
    with pytest.raises(InputError, match="already holds a scene made from /b.mp4"):
        check_output_dir(scene, source, overwrite=False)
    check_output_dir(scene, {"kind": "video", "data": "/b.mp4"}, overwrite=False)  # a re-run replaces it


def test_process_data_flags_parse():
    import tyro

    from tomato_nerf.capture.command import ImagesCommand, LlffCommand, ProcessData, VideoCommand

    parsed = tyro.cli(
        ProcessData,
        args=["video", "--data", "a.mp4", "--output-dir", "s", "--every", "3", "--masks", "m", "--camera-model", "OPENCV"],
    )
    assert isinstance(parsed.command, VideoCommand)
    assert (parsed.command.every, parsed.command.scene.masks, parsed.command.sfm.camera_model) == (3, Path("m"), "OPENCV")
    images = tyro.cli(ProcessData, args=["images", "--data", "d", "--output-dir", "s", "--pyramid"]).command
    assert isinstance(images, ImagesCommand) and images.scene.pyramid == () and images.sfm.matching == "auto"
    llff = tyro.cli(ProcessData, args=["llff", "--data", "d", "--output-dir", "s", "--downscale", "8"]).command
    assert isinstance(llff, LlffCommand) and llff.downscale == 8 and llff.scene.mask_method == "none"
