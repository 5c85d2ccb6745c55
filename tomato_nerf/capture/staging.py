"""Write a scene into a temporary folder next to the target and move it into place at the end.

An interrupted run leaves only a ``.<name>.partial-*`` folder (removed on the way out when
possible), never a half-written scene. An output folder that already holds something other than a
scene made from the same input is refused, unless ``overwrite`` is set.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Dict, Iterator

from tomato_nerf.errors import InputError

RECORD_NAME = "process_data.json"
"""The record process-data writes into each scene: the input, the options and the summary."""


def check_output_dir(output_dir: Path, source: Dict[str, Any], overwrite: bool) -> None:
    """Refuse an output folder that holds a different scene (or other files) unless ``overwrite``.

    A folder is reusable when it is absent, empty, or a scene this command made from the same
    ``source`` (same input path and kind): re-running then replaces it.
    """
    from tomato_nerf.validation import check_output_dir as check_writable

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


@contextlib.contextmanager
def staged_output(output_dir: Path) -> Iterator[Path]:
    """Yield an empty folder next to ``output_dir``; on success it replaces ``output_dir`` atomically.

    On any error (or Ctrl-C) the staging folder is deleted and ``output_dir`` is left as it was.
    """
    output_dir = output_dir.resolve()
    output_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{output_dir.name}.partial-", dir=output_dir.parent))
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    old = None
    if output_dir.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{output_dir.name}.old-", dir=output_dir.parent))
        os.replace(output_dir, old / output_dir.name)
    os.replace(staging, output_dir)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
