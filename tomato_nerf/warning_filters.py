"""Dependency warnings that tell our users nothing they can act on, hidden one by one: by exact message,
category and module, never by category alone.

* nerfstudio 1.1.5's ``nerfstudio/cameras/cameras.py`` indexes tensors with a list of index tensors
  (``self.fx[true_indices]`` in ``_generate_rays_from_coords``); torch 2.14 warns once per call site
  (six lines on every ns-eval / ns-export / demo run): "Using a non-tuple sequence for multidimensional
  indexing is deprecated ...". The result is correct on this stack; only nerfstudio can change the code.
  The same warning from any other module (ours included) still shows.

:func:`install` runs at ``import tomato_nerf``, which every entry point of ours does first and every ns-*
command does through the method registry (nerfstudio imports each plugin). The filter goes to the front of the
list, so it holds under ``-W error`` too (these warnings are not ours to fix); a ``warnings.simplefilter`` or
``catch_warnings`` after the import (pytest's ``-W`` per test) wins as usual.
"""

from __future__ import annotations

import re
import warnings

CAMERAS_INDEXING_MESSAGE = "Using a non-tuple sequence for multidimensional indexing is deprecated"
"""The start of torch's message (``warnings`` matches a filter's message at the start of the warning's)."""
CAMERAS_MODULE = r"nerfstudio\.cameras\.cameras\Z"
"""The module the warning is attributed to (``warnings`` matches module names at their start: ``\\Z`` ends it)."""


def install() -> None:
    """Add the filters above at the front of ``warnings.filters`` (idempotent: an identical filter is replaced)."""
    warnings.filterwarnings("ignore", message=re.escape(CAMERAS_INDEXING_MESSAGE), category=UserWarning,
                            module=CAMERAS_MODULE)
