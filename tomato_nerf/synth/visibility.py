"""Which neighbour plants a near-background scene's cameras actually see (for scene.json and the tests).

Per view, one ray per pixel of a coarse copy of the camera (at most ``VISIBILITY_RES`` px wide) is cast
against the target, every neighbour and the room; a pixel belongs to whatever is hit first (the same
rule the renderer uses). A neighbour is *visible* in a view when it owns at least ``min_fraction`` of the
pixels, and *behind* the target when, in addition, its centre lies within ``behind_deg`` of the target's
centre in azimuth as seen from the camera (straight behind it, partly hidden by it).
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Int

from tomato_nerf.synth.cameras import PinholeCamera
from tomato_nerf.synth.plant import Plant
from tomato_nerf.synth.raycast import OffsetGrid, PinholeGrid, cast, coarse_camera
from tomato_nerf.synth.surroundings import Surroundings

VISIBILITY_RES = 64


def owners(plant: Plant, surroundings: Surroundings, camera: PinholeCamera) -> Int[np.ndarray, "h w"]:
    """Per pixel (centre ray): 0 the target, ``k + 1`` neighbour ``k``, -1 floor / wall / sky."""
    grid = PinholeGrid(camera, 1)
    nearest = cast(list(plant.groups().values()), grid).t.reshape(-1).copy()
    owner = np.where(np.isfinite(nearest), 0, -1)
    for k, nb in enumerate(surroundings.neighbours):
        t = cast(list(nb.plant.groups().values()), OffsetGrid(grid, nb.offset)).t.reshape(-1)
        closer = t < nearest
        nearest[closer], owner[closer] = t[closer], k + 1
    origin, dirs = grid.rays_at(np.arange(len(nearest)))
    t_room, _ = surroundings.intersect(origin, dirs)
    owner[t_room < nearest] = -1
    return owner.reshape(grid.shape)


def neighbour_visibility(
    plant: Plant,
    surroundings: Surroundings,
    cameras: list[PinholeCamera],
    min_fraction: float = 0.002,
    behind_deg: float = 5.0,
    res: int = VISIBILITY_RES,
) -> list[dict]:
    """Per neighbour: ``views_visible`` (views where it owns >= ``min_fraction`` of the pixels),
    ``views_behind`` (of those, views where it stands within ``behind_deg`` of straight behind the target),
    ``max_fraction`` (the largest share of a view's pixels it owns)."""
    lo, hi = plant.aabb()
    centre = 0.5 * (lo + hi)
    n = len(surroundings.neighbours)
    visible, behind, largest = np.zeros(n, int), np.zeros(n, int), np.zeros(n)
    for camera in cameras:
        owner = owners(plant, surroundings, coarse_camera(camera, res))
        fractions = np.bincount(owner.reshape(-1) + 1, minlength=n + 2)[2:] / owner.size
        to_target = centre[:2] - camera.position[:2]
        for k, nb in enumerate(surroundings.neighbours):
            to_nb = centre[:2] + nb.offset[:2] - camera.position[:2]
            angle = np.degrees(abs(np.arctan2(to_target[0] * to_nb[1] - to_target[1] * to_nb[0], to_target @ to_nb)))
            seen = fractions[k] >= min_fraction
            visible[k] += int(seen)
            behind[k] += int(seen and angle < behind_deg)
            largest[k] = max(largest[k], fractions[k])
    return [
        {"position": nb.offset.tolist(), "views_visible": int(v), "views_behind": int(b), "max_fraction": round(float(f), 4)}
        for nb, v, b, f in zip(surroundings.neighbours, visible, behind, largest)
    ]
