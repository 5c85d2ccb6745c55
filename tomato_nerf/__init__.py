"""Tomato-NeRF: a nerfstudio plugin that reconstructs tomato plants from a phone video."""

__version__ = "0.1.0"
