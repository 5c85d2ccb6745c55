"""Synthetic tomato plants with exact ground truth (``tomato-nerf synth``): images, masks, depth, poses, surface."""

from tomato_nerf.synth.scene import SceneInfo, make_scene

__all__ = ["SceneInfo", "make_scene"]
