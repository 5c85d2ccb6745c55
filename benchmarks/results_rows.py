"""Results files on disk: reading rows, atomic writes, replacing one row of a ``*.jsonl`` file in place, and the
model a run kept."""

from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

from benchmarks.suite import row_key
from tomato_nerf.staging import staged_file


def load_rows(path: Path) -> List[dict]:
    """The rows of a results file, one JSON object per non-blank line."""
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def kept_config(row: dict) -> Optional[Path]:
    """The config.yml of the model a run kept in its ``work_dir`` (the latest if several), or None."""
    configs = sorted(Path(row["work_dir"]).glob("runs/*/*/*/config.yml")) if row.get("work_dir") else []
    return configs[-1] if configs else None


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to a staged file beside ``path``, then rename it over ``path`` (never half-written)."""
    with staged_file(path) as temporary:
        temporary.write_text(text)


def same_run(a: dict, b: dict) -> bool:
    """One run's row: same start time and same run key (the two runs of a pair start in the same second)."""
    return a.get("time") == b.get("time") and row_key(a) == row_key(b)


def replace_row(results: Path, row: dict) -> None:
    """Re-read ``results`` and swap in ``row`` for its run (other processes may have appended rows meanwhile)."""
    current = load_rows(results)
    write_atomic(results, "".join(json.dumps(row if same_run(other, row) else other) + "\n" for other in current))
