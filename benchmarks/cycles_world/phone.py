"""What a phone does to a rendered frame: auto-exposure drift, a little barrel distortion, sensor noise.

- Exposure: frame ``k`` is scaled by ``g_k = 2^(A sin(2 pi k / P + phase))`` (``A`` stops, period ``P`` frames)
  in linear light, with a white-balance tilt of a fifth of it on red and blue, as a phone's auto-exposure
  breathes when the bright floor or the dark canopy fills more of the frame.
- Lens: the Brown-Conrady radial model ``x_d = x (1 + k1 r^2)`` (normalised coordinates, ``k1`` < 0 barrel),
  applied to the photo (bilinear) and to the mask and depth (nearest); ``transforms.json`` records ``k1``.
- Noise: shot noise ``sigma^2 = a * linear + b`` in linear light, then 8-bit quantisation.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from tomato_nerf.synth.lighting import linear_to_srgb, srgb_to_linear  # the sRGB standard's transfer, not a world


@dataclass(frozen=True)
class PhoneOptions:
    exposure_stops: float = 0.25
    """Amplitude A of the exposure drift (stops); 0: fixed exposure."""
    exposure_period: float = 17.0
    k1: float = -0.04
    """Radial distortion (0: a pinhole)."""
    shot_noise: float = 0.0008
    read_noise: float = 0.00002


def exposure_gains(frame: int, options: PhoneOptions, phase: float) -> np.ndarray:
    """Per-channel gains (R, G, B) of frame ``frame`` (module docstring)."""
    stops = options.exposure_stops * np.sin(2 * np.pi * frame / options.exposure_period + phase)
    tilt = 0.2 * stops
    return 2.0 ** np.array([stops + tilt, stops, stops - tilt])


def distortion_maps(width: int, height: int, fx: float, k1: float) -> tuple:
    """cv2.remap maps: for every output (distorted) pixel the pinhole pixel it shows (``x_u`` solving
    ``x_d = x_u (1 + k1 |x_u|^2)`` by three fixed-point steps)."""
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    xd, yd = (u - width / 2) / fx, (v - height / 2) / fx
    xu, yu = xd.copy(), yd.copy()
    for _ in range(3):
        scale = 1.0 + k1 * (xu ** 2 + yu ** 2)
        xu, yu = xd / scale, yd / scale
    return (xu * fx + width / 2 - 0.5).astype(np.float32), (yu * fx + height / 2 - 0.5).astype(np.float32)


def phone_frame(photo: np.ndarray, mask: np.ndarray, depth: np.ndarray, frame: int, fx: float, options: PhoneOptions,
                rng: np.random.Generator, phase: float) -> tuple:
    """(photo uint8, mask bool, depth float) as the phone records them (module docstring)."""
    height, width = mask.shape
    linear = srgb_to_linear(photo.astype(np.float32) / 255.0) * exposure_gains(frame, options, phase)
    if options.k1:
        map_x, map_y = distortion_maps(width, height, fx, options.k1)
        linear = cv2.remap(linear.astype(np.float32), map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        mask = cv2.remap(mask.astype(np.uint8), map_x, map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE) > 0
        depth = cv2.remap(depth.astype(np.float32), map_x, map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    sigma = np.sqrt(options.shot_noise * np.clip(linear, 0.0, None) + options.read_noise)
    linear = linear + rng.normal(size=linear.shape) * sigma
    return np.round(linear_to_srgb(linear) * 255.0).astype(np.uint8), mask, depth
