"""Tomato-NeRF: a nerfstudio plugin that reconstructs tomato plants from a phone video."""

from tomato_nerf import warning_filters as _warning_filters

__version__ = "0.1.0"

_warning_filters.install()  # nerfstudio's cameras.py indexing warnings only (see tomato_nerf.warning_filters)
