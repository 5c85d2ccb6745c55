"""The capture sweep's camera paths: partial orbits, two loops, a set radius (no rendering)."""

from __future__ import annotations

import numpy as np

from tomato_nerf.synth.cameras import CameraPath, orbit_cameras, path_cameras

CENTRE = np.array([0.0, 0.0, 0.4])


def _azimuths(cameras) -> np.ndarray:
    return np.degrees(np.arctan2([c.position[1] for c in cameras], [c.position[0] for c in cameras])) % 360


def test_a_partial_orbit_spans_its_arc_end_to_end():
    cameras = orbit_cameras(CENTRE, 1.0, 0.6, 10, 32, 50.0, arc_deg=180.0)
    azimuths = _azimuths(cameras)
    assert azimuths[0] == 0.0 and np.isclose(azimuths[-1], 180.0)
    assert np.allclose(np.diff(azimuths), 20.0)
    full = _azimuths(orbit_cameras(CENTRE, 1.0, 0.6, 10, 32, 50.0))
    assert np.allclose(np.diff(full), 36.0)  # a full orbit does not repeat its first view


def test_two_loops_split_the_views_at_their_two_heights_all_looking_at_the_centre():
    path = CameraPath(second_elevation_deg=35.0)
    cameras = path_cameras(CENTRE, 1.2, 9, 32, 50.0, path.elevations(0.0))
    heights = np.array([c.position[2] for c in cameras])
    assert np.allclose(heights[:5], CENTRE[2]) and np.allclose(heights[5:], CENTRE[2] + 1.2 * np.tan(np.radians(35.0)))
    for camera in cameras:
        towards = CENTRE - camera.position
        assert np.dot(camera.forward, towards / np.linalg.norm(towards)) > 1 - 1e-9
    assert all(np.isclose(np.hypot(*c.position[:2]), 1.2) for c in cameras)
