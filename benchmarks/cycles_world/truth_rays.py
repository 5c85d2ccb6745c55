"""Per-view truth of a Cycles-world scene by ray casting its meshes (open3d's Embree scene), one ray through each
pixel's centre: the target plant's mask and the z-depth (along the camera axis, metres) of the first surface.

The roof glass is left out (the photo sees through it); the rays are the pinhole camera's
(:meth:`tomato_nerf.synth.cameras.PinholeCamera.pixel_directions`), as Cycles renders it before the phone's lens.
"""

from __future__ import annotations

from typing import List, Tuple

import numpy as np
import open3d as o3d

from benchmarks.cycles_world.plant import Mesh
from tomato_nerf.synth.cameras import PinholeCamera


class TruthRays:
    def __init__(self, meshes: List[Mesh]):
        self.scene = o3d.t.geometry.RaycastingScene()
        self.target: set = set()
        for mesh in meshes:
            if mesh.material == "glass":
                continue
            geometry = o3d.t.geometry.TriangleMesh(o3d.core.Tensor(mesh.vertices.astype(np.float32)),
                                                   o3d.core.Tensor(mesh.faces.astype(np.int32)))
            index = self.scene.add_triangles(geometry)
            if mesh.target:
                self.target.add(index)

    def view(self, camera: PinholeCamera) -> Tuple[np.ndarray, np.ndarray]:
        """(mask, z-depth; 0 where no surface is hit) of ``camera``."""
        directions = camera.pixel_directions()
        origins = np.broadcast_to(camera.position, directions.shape)
        rays = np.concatenate([origins, directions], axis=-1).reshape(-1, 6).astype(np.float32)
        hits = self.scene.cast_rays(o3d.core.Tensor(rays))
        t = hits["t_hit"].numpy().reshape(directions.shape[:2])
        ids = hits["geometry_ids"].numpy().reshape(directions.shape[:2])
        mask = np.isin(ids, list(self.target)) & np.isfinite(t)
        depth = np.where(np.isfinite(t), t * (directions @ camera.forward), 0.0)
        return mask, depth.astype(np.float32)
