"""The output folder of a command: can it be created and written? Checked before any work is done."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Union

from tomato_nerf.errors import InputError


def check_output_dir(output_dir: Union[str, Path]) -> None:
    """Raise :class:`InputError` when ``output_dir`` cannot be created or written (checked before any work)."""
    output_dir = Path(output_dir).expanduser().absolute()
    ancestor = output_dir
    while not ancestor.exists():
        if ancestor.is_symlink():
            raise InputError("is a broken symbolic link", path=ancestor, fix="remove it or choose another output folder")
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise InputError(
            f"cannot create the output folder: {ancestor} is a file, not a folder", path=output_dir,
            fix="choose another output folder",
        )
    if not os.access(ancestor, os.W_OK | os.X_OK):
        raise InputError(
            f"cannot create the output folder: no write permission in {ancestor}", path=output_dir,
            fix="choose a folder you can write to",
        )
