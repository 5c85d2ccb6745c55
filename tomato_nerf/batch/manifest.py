"""The batch manifest: one plant per row (YAML list of mappings, or CSV with a header), checked whole first.

Every problem is an :class:`InputError` naming the file, the row and the problem, raised before anything
is written. Relative paths are taken from the manifest's folder, so a manifest travels with its data.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional

from tomato_nerf.errors import InputError

COLUMNS = ("name", "scene", "images", "video", "truth", "method", "budget_s", "plant", "visit")
SOURCES = ("scene", "images", "video")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")  # a plant's name is its output folder's name


@dataclass(frozen=True)
class PlantSpec:
    """One manifest row, paths absolute: exactly one source (``source_kind`` in scene / images / video)."""

    name: str
    source_kind: str
    source: Path
    truth: Optional[Path] = None
    method: Optional[str] = None
    budget_s: Optional[float] = None
    plant: Optional[str] = None
    """The plant this row filmed, when several rows are visits of one plant (``growth`` compares them)."""
    visit: Optional[float] = None
    """The day of that visit (e.g. 0, 7, 14)."""


def _read_rows(path: Path) -> List[Dict[str, Any]]:
    if path.suffix.lower() in (".yaml", ".yml"):
        import yaml

        try:
            data = yaml.safe_load(path.read_text())
        except yaml.YAMLError as error:
            raise InputError(f"is not valid YAML ({str(error).splitlines()[0]})", path=path) from None
        if isinstance(data, dict) and "plants" in data:
            data = data["plants"]
        if not isinstance(data, list) or not all(isinstance(row, dict) for row in data):
            raise InputError("must be a YAML list of plants (one mapping per plant)", path=path,
                             fix="write e.g. '- {name: p1, scene: scenes/p1}'")
        return data
    if path.suffix.lower() == ".csv":
        with open(path, newline="") as handle:
            reader = csv.DictReader(handle)
            rows = [row for row in reader]
        if reader.fieldnames is None:
            raise InputError("is empty (a CSV header and one row per plant are needed)", path=path)
        if any(None in row for row in rows):
            bad = next(i for i, row in enumerate(rows, start=1) if None in row)
            raise InputError(f"row {bad}: more values than header columns", path=path)
        return [{key: value for key, value in row.items() if value not in ("", None)} for row in rows]
    raise InputError(f"unknown manifest format {path.suffix!r}", path=path, fix="use a .yaml, .yml or .csv file")


def _row_spec(row: Dict[str, Any], number: int, folder: Path, manifest: Path) -> PlantSpec:
    def fail(problem: str, fix: Optional[str] = None) -> InputError:
        return InputError(f"row {number}: {problem}", path=manifest, fix=fix)

    unknown = sorted(set(row) - set(COLUMNS))
    if unknown:
        raise fail(f"unknown column {unknown[0]!r}", fix=f"the columns are {', '.join(COLUMNS)}")
    name = str(row.get("name", "")).strip()
    if not name:
        raise fail("no 'name'")
    if not _NAME.match(name):
        raise fail(f"name {name!r} is not a folder name", fix="use letters, digits, '.', '_' and '-'")
    given = [kind for kind in SOURCES if row.get(kind) not in (None, "")]
    if len(given) != 1:
        raise fail(f"plant {name!r} needs exactly one of {', '.join(SOURCES)} (got {len(given)})")
    kind = given[0]

    def existing(column: str) -> Path:
        path = Path(str(row[column])).expanduser()
        path = path if path.is_absolute() else folder / path
        if not path.exists():
            raise fail(f"{column} {path} does not exist")
        return path

    source = existing(kind)
    if kind == "scene" and not (source / "transforms.json").is_file():
        raise fail(f"scene {source} has no transforms.json", fix="give a process-data or synth output folder")
    if kind == "images" and not source.is_dir():
        raise fail(f"images {source} is not a folder")
    if kind == "video" and not source.is_file():
        raise fail(f"video {source} is not a file")
    truth = existing("truth") if row.get("truth") not in (None, "") else None
    budget = row.get("budget_s")
    if budget not in (None, ""):
        try:
            budget = float(budget)
        except (TypeError, ValueError):
            raise fail(f"budget_s {budget!r} is not a number of seconds") from None
        if not math.isfinite(budget) or budget <= 0:
            raise fail(f"budget_s must be a positive number of seconds (got {budget})")
    else:
        budget = None
    method = str(row["method"]).strip() if row.get("method") not in (None, "") else None
    plant = str(row["plant"]).strip() if row.get("plant") not in (None, "") else None
    visit = row.get("visit")
    if visit not in (None, ""):
        try:
            visit = float(visit)
        except (TypeError, ValueError):
            raise fail(f"visit {visit!r} is not a day number", fix="give the visit's day, e.g. 0, 7, 14") from None
        if not math.isfinite(visit):
            raise fail(f"visit must be a finite day number (got {visit})")
    else:
        visit = None
    if (plant is None) != (visit is None):
        raise fail("'plant' and 'visit' go together", fix="give both (the plant filmed and the day), or neither")
    return PlantSpec(name, kind, source.resolve(), truth.resolve() if truth else None, method, budget, plant, visit)


def load_manifest(path: Path, known_methods: Optional[List[str]] = None) -> List[PlantSpec]:
    """All rows as :class:`PlantSpec`, or an :class:`InputError` for the first bad row (rows count from 1)."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise InputError("manifest does not exist" if not path.exists() else "manifest is not a file", path=path)
    rows = _read_rows(path)
    if not rows:
        raise InputError("lists no plants", path=path)
    specs: List[PlantSpec] = []
    seen: Dict[str, int] = {}
    for number, row in enumerate(rows, start=1):
        spec = _row_spec(row, number, path.resolve().parent, path)
        if spec.name in seen:
            raise InputError(f"row {number}: plant {spec.name!r} already named in row {seen[spec.name]}", path=path,
                             fix="give every plant its own name")
        if known_methods is not None and spec.method is not None and spec.method not in known_methods:
            raise InputError(f"row {number}: unknown method {spec.method!r}", path=path,
                             fix=f"use one of {', '.join(sorted(known_methods))}")
        seen[spec.name] = number
        twin = next((other for other in specs if spec.plant is not None and (other.plant, other.visit) == (spec.plant, spec.visit)), None)
        if twin is not None:
            raise InputError(f"row {number}: plant {spec.plant!r} visit {spec.visit:g} already given by {twin.name!r}",
                             path=path, fix="give each visit of a plant its own day")
        specs.append(spec)
    return specs
