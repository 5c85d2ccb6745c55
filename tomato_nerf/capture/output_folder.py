"""Which output folder process-data may write: one that holds something other than a scene made from the
same input is refused, unless ``overwrite`` is set. The scene itself is written through
:func:`tomato_nerf.staging.staged_dir`, so an interrupted run never leaves a half-written scene.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict

from tomato_nerf.checks.output_dir import check_output_dir as check_writable
from tomato_nerf.errors import InputError

RECORD_NAME = "process_data.json"
"""The record process-data writes into each scene: the input, the options and the summary."""


def check_output_dir(output_dir: Path, source: Dict[str, Any], overwrite: bool) -> None:
    """Refuse an output folder that holds a different scene (or other files) unless ``overwrite``.

    A folder is reusable when it is absent, empty, or a scene this command made from the same
    ``source`` (same input path and kind): re-running then replaces it.
    """
    if output_dir.exists() and not output_dir.is_dir():
        raise InputError("exists and is not a folder", path=output_dir, fix="choose another --output-dir")
    check_writable(output_dir)  # a file in the way of a parent folder, or no permission: said before any work
    if overwrite or not output_dir.exists() or not any(output_dir.iterdir()):
        return
    record_path = output_dir / RECORD_NAME
    previous = None
    if record_path.exists():
        try:
            previous = json.loads(record_path.read_text()).get("source")
        except (json.JSONDecodeError, OSError, AttributeError):
            previous = None
    if previous == source:
        return
    what = f"a scene made from {previous.get('data')}" if isinstance(previous, dict) else "other files"
    raise InputError(
        f"already holds {what}", path=output_dir, fix="choose an empty --output-dir or pass --overwrite"
    )
