"""``OUT/summary.csv`` and ``OUT/summary.md``: one row per plant in manifest order, rewritten atomically."""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any, Dict, List, Optional

from tomato_nerf.staging import staged_file

FIELDS = ("name", "status", "reason", "seconds", "steps", "resumed_from_step", "psnr", "c2c_mean_mm", "height",
          "height_unit", "fruit_count", "method")


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.2f}"
    return str(value)


def summary_rows(names: List[str], records: Dict[str, Dict[str, Any]]) -> List[Dict[str, str]]:
    """Rows for every plant of the manifest; those not finished yet read ``pending``."""
    rows = []
    for name in names:
        record: Optional[Dict[str, Any]] = records.get(name)
        if record is None:
            rows.append({field: "" for field in FIELDS} | {"name": name, "status": "pending"})
        else:
            rows.append({field: _cell(record.get(field)) for field in FIELDS})
    return rows


def write_summary(output_dir: Path, names: List[str], records: Dict[str, Dict[str, Any]]) -> None:
    """Both files, each through :func:`staged_file` (a reader never sees half a table)."""
    rows = summary_rows(names, records)
    with staged_file(Path(output_dir) / "summary.csv") as path:
        with open(path, "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=FIELDS)
            writer.writeheader()
            writer.writerows(rows)
    header = ["plant", "status", "reason", "seconds", "steps", "resumed from step", "PSNR (dB)", "C2C mean (mm)",
              "height", "unit", "fruit", "method"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        lines.append("| " + " | ".join(row[field].replace("|", "\\|") for field in FIELDS) + " |")
    done = sum(row["status"] == "done" for row in rows)
    failed = sum(row["status"] == "failed" for row in rows)
    text = f"# Batch summary\n\n{done} done, {failed} failed, {len(rows) - done - failed} pending\n\n" + "\n".join(lines) + "\n"
    with staged_file(Path(output_dir) / "summary.md") as path:
        path.write_text(text)
