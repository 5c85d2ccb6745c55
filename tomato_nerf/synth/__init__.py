"""Synthetic tomato plants with exact ground truth (``tomato-nerf synth``): images, masks, depth, poses, surface."""

from tomato_nerf.synth.scene import make_scene
from tomato_nerf.synth.scene_folder import SceneInfo

__all__ = ["SceneInfo", "make_scene"]
