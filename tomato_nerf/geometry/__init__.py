"""Point-cloud evaluation against a reference scan (`tomato-nerf compare`).

API: :func:`compare_clouds` (arrays), :func:`compare_files` (files, writes the report), :class:`CompareOptions`,
:class:`ComparisonResult` (``.to_dict()``).
"""

from tomato_nerf.geometry.compare import CompareOptions, ComparisonResult, compare_clouds
from tomato_nerf.geometry.compare_files import compare_files

__all__ = ["CompareOptions", "ComparisonResult", "compare_clouds", "compare_files"]
