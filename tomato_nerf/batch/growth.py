"""``OUT/growth/<plant>/``: growth between the visits of every plant the manifest filmed more than once.

Rows with the same ``plant`` are its visits, in the order of their ``visit`` day; the visits whose traits were
measured (``OUT/<name>/traits/traits.json``) are compared by :func:`tomato_nerf.traits.growth.follow_fruit`.
``OUT/growth.md`` holds one line per interval.
"""

from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Sequence

from tomato_nerf.batch.manifest import PlantSpec
from tomato_nerf.batch.plant_job import one_line_reason
from tomato_nerf.errors import InputError
from tomato_nerf.staging import staged_file


def write_growth(output_dir: Path, specs: Sequence[PlantSpec], records: Dict[str, dict]) -> List[dict]:
    """Growth of every plant with two or more measured visits; one row per interval (or per plant that failed)."""
    from tomato_nerf.traits.growth import follow_fruit, interval_summary, visit_from_traits
    from tomato_nerf.traits.growth_command import read_traits, write_growth_outputs

    plants: Dict[str, List[PlantSpec]] = {}
    for spec in specs:
        if spec.plant is not None:
            plants.setdefault(spec.plant, []).append(spec)
    rows: List[dict] = []
    for plant, visits in sorted(plants.items()):
        measured = [spec for spec in sorted(visits, key=lambda s: s.visit)
                    if records.get(spec.name, {}).get("status") == "done"
                    and (Path(output_dir) / spec.name / "traits" / "traits.json").is_file()]
        if len(measured) < 2:
            rows.append({"plant": plant, "reason": f"{len(measured)} of {len(visits)} visits measured"})
            continue
        try:
            read = [visit_from_traits(spec.name, read_traits(Path(output_dir) / spec.name)) for spec in measured]
            for visit, spec in zip(read, measured):
                visit.days = spec.visit
            record = follow_fruit(read)
        except InputError as error:
            rows.append({"plant": plant, "reason": one_line_reason(error)})
            continue
        write_growth_outputs(Path(output_dir) / "growth" / plant, record)
        rows.extend({"plant": plant, **interval_summary(record, step)} for step in range(len(record.intervals)))
    if rows:
        _write_table(Path(output_dir) / "growth.md", rows)
    return rows


def _write_table(path: Path, rows: List[dict]) -> None:
    lines = ["# Growth between visits", "", "| plant | from | to | days | head growth (m) | new leaves | fruit followed | "
             "diameter increase (mm, median) | fruit gone | fruit new |", "|" + "---|" * 10]
    for row in rows:
        if "reason" in row:
            lines.append(f"| {row['plant']} | {row['reason']} |" + " |" * 8)
            continue
        cells = [row["plant"], row["from"], row["to"], row["days"], row["head_growth_m"], row["new_leaves_long"],
                 row["fruit_matched"], row["diameter_increase_mm_median"], row["fruit_gone"], row["fruit_new"]]
        lines.append("| " + " | ".join("" if c is None else str(c) for c in cells) + " |")
    with staged_file(path) as staged:
        staged.write_text("\n".join(lines) + "\n")
