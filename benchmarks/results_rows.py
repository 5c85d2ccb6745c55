"""Results files on disk: atomic writes, and replacing one row of a ``*.jsonl`` file in place."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from benchmarks.suite import row_key


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path``, then rename it over ``path`` (never half-written)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(handle, "w") as out:
        out.write(text)
    os.replace(temporary, path)


def same_run(a: dict, b: dict) -> bool:
    """One run's row: same start time and same run key (the two runs of a pair start in the same second)."""
    return a.get("time") == b.get("time") and row_key(a) == row_key(b)


def replace_row(results: Path, row: dict) -> None:
    """Re-read ``results`` and swap in ``row`` for its run (other processes may have appended rows meanwhile)."""
    current = [json.loads(line) for line in results.read_text().splitlines() if line.strip()]
    write_atomic(results, "".join(json.dumps(row if same_run(other, row) else other) + "\n" for other in current))
