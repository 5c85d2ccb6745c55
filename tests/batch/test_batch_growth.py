"""`tomato-nerf batch` with visits: rows of one plant compared by growth once their traits are measured."""

from __future__ import annotations

import json
from pathlib import Path

from tests.traits.test_traits_growth import _traits_of_visit
from tomato_nerf.batch.growth import write_growth
from tomato_nerf.batch.manifest import PlantSpec


def test_visits_of_one_plant_give_its_growth_and_a_lone_or_failed_plant_says_why(tmp_path: Path):
    specs = [PlantSpec(f"p1-day{day}", "scene", tmp_path, plant="p1", visit=float(day)) for day in (7, 0)]  # not in order
    specs += [PlantSpec("p2-day0", "scene", tmp_path, plant="p2", visit=0.0),
              PlantSpec("p2-day7", "scene", tmp_path, plant="p2", visit=7.0), PlantSpec("single", "scene", tmp_path)]
    for spec, (age, yaw) in zip(specs[:2], ((51.0, 60.0), (44.0, 0.0))):
        traits, _, _ = _traits_of_visit(age, yaw, (0.2, 0.1))
        (tmp_path / spec.name / "traits").mkdir(parents=True)
        (tmp_path / spec.name / "traits" / "traits.json").write_text(json.dumps(traits))
    records = {spec.name: {"status": "done"} for spec in specs} | {"p2-day7": {"status": "failed"}}
    rows = write_growth(tmp_path, specs, records)
    p1 = [row for row in rows if row["plant"] == "p1"]
    assert len(p1) == 1 and p1[0]["from"] == "p1-day0" and p1[0]["days"] == 7.0 and p1[0]["fruit_matched"] >= 5
    assert p1[0]["head_growth_m"] > 0.1
    assert [row["reason"] for row in rows if row["plant"] == "p2"] == ["0 of 2 visits measured"]
    assert (tmp_path / "growth" / "p1" / "growth.json").is_file() and (tmp_path / "growth" / "p1" / "growth.png").is_file()
    table = (tmp_path / "growth.md").read_text()
    assert "| p1 | p1-day0 | p1-day7 | 7.0 |" in table and "| p2 | 0 of 2 visits measured |" in table
