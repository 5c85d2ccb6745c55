"""Unpickle numpy-array containers without running arbitrary code.

A pickle may name any importable callable (``os.system``, ``subprocess.Popen`` ...) and call it while
loading. :class:`NumpyOnlyUnpickler` resolves only the three globals that numpy itself uses to
pickle an ``ndarray`` (``_reconstruct``, ``ndarray``, ``dtype``) and refuses every other one, so a
file of nested dicts/lists of float arrays loads and anything else fails with ``UnpicklingError``.
"""

from __future__ import annotations

import io
import pickle
from typing import Any

import numpy as np

try:  # numpy >= 2 moved the implementation module; pickles written by numpy 1 name numpy.core
    from numpy._core.multiarray import _reconstruct as _np_reconstruct
except ImportError:  # numpy 1.x
    from numpy.core.multiarray import _reconstruct as _np_reconstruct

_ALLOWED_GLOBALS: dict[tuple[str, str], Any] = {
    ("numpy.core.multiarray", "_reconstruct"): _np_reconstruct,
    ("numpy._core.multiarray", "_reconstruct"): _np_reconstruct,
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
}


class NumpyOnlyUnpickler(pickle.Unpickler):
    """An unpickler whose ``find_class`` knows numpy's array reconstruction globals only."""

    def find_class(self, module: str, name: str) -> Any:
        try:
            return _ALLOWED_GLOBALS[(module, name)]
        except KeyError:
            raise pickle.UnpicklingError(
                f"refusing to load global {module}.{name}: only numpy arrays are allowed"
            ) from None

    def persistent_load(self, pid: Any) -> Any:
        raise pickle.UnpicklingError("refusing persistent id in a numpy-only pickle")


def numpy_only_loads(data: bytes) -> Any:
    """Unpickle ``data`` that may contain only builtin containers/scalars and numpy arrays."""
    return NumpyOnlyUnpickler(io.BytesIO(data)).load()
