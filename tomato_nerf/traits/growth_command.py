"""`tomato-nerf growth VISIT VISIT ... --output-dir DIR`: what grew between visits of one plant."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional

import numpy as np
import tyro
from typing_extensions import Annotated

from tomato_nerf.errors import InputError
from tomato_nerf.traits.growth import GrowthOptions, GrowthRecord, follow_fruit, interval_summary, visit_from_traits

STAGE_COLOURS = {"green": "#3a8f3a", "breaker": "#c8b040", "turning": "#e0a030", "pink": "#e07060",
                 "light red": "#e04a3a", "red": "#b01818"}


@dataclass
class Growth:
    """Compare visits of one plant (e.g. a week apart): head growth, new leaves and trusses, every fruit followed
    from visit to visit (its diameter increase; picked and new fruit).

    Each visit is a `tomato-nerf traits` output (its traits.json, or the folder holding it, or a batch / demo plant
    folder with traits/traits.json) of a metric scene. Writes growth.json and growth.png (each visit from the side,
    fruit numbered alike across visits) to --output-dir.
    """

    visits: Annotated[tyro.conf.Positional[List[Path]], tyro.conf.arg(metavar="VISIT")]
    """The visits' traits, in the order they were made."""
    output_dir: Path = Path("growth")
    """Folder for growth.json and growth.png (replaced if it holds an earlier growth output)."""
    days: Optional[List[float]] = None
    """The day of each visit (e.g. 0 7 14), for the intervals' lengths."""
    options: Annotated[GrowthOptions, tyro.conf.arg(name="")] = field(default_factory=GrowthOptions)

    def main(self) -> dict:
        from tomato_nerf.checks.output_dir import check_output_dir

        if self.days is not None and len(self.days) != len(self.visits):
            raise InputError(f"{len(self.days)} --days for {len(self.visits)} visits", fix="give one day per visit")
        visits = [visit_from_traits(str(path), read_traits(path)) for path in self.visits]
        for visit, day in zip(visits, self.days or [None] * len(visits)):
            visit.days = day
        record = follow_fruit(visits, self.options)
        target = Path(self.output_dir).expanduser().absolute()
        check_output_dir(target)
        if target.exists() and any(target.iterdir()) and not (target / "growth.json").exists():
            raise InputError("exists and does not hold an earlier growth output", path=target,
                             fix="choose an empty or new --output-dir")
        data = write_growth_outputs(target, record)
        for interval in data["intervals"]:
            print(f"{interval['from']} -> {interval['to']}: head +{interval['head_growth_m']} m, "
                  f"{interval['new_leaves_long']} new leaves, {interval['fruit_matched']} fruit followed "
                  f"(diameter +{interval['diameter_increase_mm_median']} mm median), {interval['fruit_gone']} gone, "
                  f"{interval['fruit_new']} new")
        print(f"Wrote {target / 'growth.json'} and growth.png")
        return data


def read_traits(path: Path) -> dict:
    """The traits.json at ``path``, in the folder ``path``, or in ``path/traits/`` (a batch or demo plant folder)."""
    path = Path(path)
    for candidate in (path, path / "traits.json", path / "traits" / "traits.json"):
        if candidate.is_file():
            try:
                return json.loads(candidate.read_text())
            except json.JSONDecodeError as error:
                raise InputError(f"is not valid JSON ({error.msg}, line {error.lineno})", path=candidate,
                                 fix="give the traits.json tomato-nerf traits wrote") from None
    raise InputError("holds no traits.json", path=path, fix="give a tomato-nerf traits output (or its traits.json)")


def write_growth_outputs(target: Path, record: GrowthRecord) -> dict:
    """growth.json and growth.png of ``record`` into ``target``, replaced whole (:func:`staged_dir`); the data."""
    from tomato_nerf.staging import staged_dir

    data = growth_dict(record)
    with staged_dir(target) as staging:
        (staging / "growth.json").write_text(json.dumps(data, indent=1))
        plot_growth(staging / "growth.png", record)
    return data


def growth_dict(record: GrowthRecord) -> dict:
    """growth.json: every visit's headline traits, every interval's changes and the fruit tracks."""
    return {
        "visits": [{"visit": visit.name, "day": visit.days, "stem_length_m": visit.stem_length,
                    "height_m": visit.height, "leaf_count_long": visit.leaf_count_long,
                    "truss_count": visit.truss_count, "fruit_count": len(visit.fruit)} for visit in record.visits],
        "intervals": [interval_summary(record, step) for step in range(len(record.intervals))],
        "fruit_tracks": [[None if k is None else k + 1 for k in track] for track in record.tracks],
        "method": "visits registered on the stem's foot and the yaw that pairs most fruit; fruit paired by the "
                  "Hungarian assignment within the match distance (tomato_nerf/traits/growth.py)",
    }


def plot_growth(path: Path, record: GrowthRecord) -> None:
    """Each visit from the side (x, z in the first visit's frame), fruit coloured by stage, numbered by track."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    count = len(record.visits)
    fig, axes = plt.subplots(1, count, figsize=(3.0 * count, 6.0), sharey=True, squeeze=False)
    number = {}
    for t, track in enumerate(record.tracks, start=1):
        for v, k in enumerate(track):
            if k is not None:
                number[(v, k)] = t
    reach = max([float(np.abs(v.fruit[:, 0]).max()) for v in record.visits if len(v.fruit)] + [0.2]) + 0.08
    top = max([float(v.fruit[:, 2].max()) for v in record.visits if len(v.fruit)] +
              [v.height or 0.0 for v in record.visits]) * 1.05 + 0.05
    for v, (visit, ax) in enumerate(zip(record.visits, axes[0])):
        if visit.height:
            ax.plot([0, 0], [0, visit.stem_length or visit.height], color="#4a6b2a", lw=2)
        for k, (centre, diameter, stage) in enumerate(zip(visit.fruit, visit.diameters_mm, visit.stages)):
            ax.add_patch(plt.Circle((centre[0], centre[2]), diameter / 2000.0, color=STAGE_COLOURS.get(stage, "grey"),
                                    alpha=0.8))
            ax.annotate(str(number[(v, k)]), (centre[0] + diameter / 2000.0 + 0.008, centre[2]), fontsize=7,
                        ha="left", va="center")
        day = f"day {visit.days:g}" if visit.days is not None else f"visit {v + 1}"
        ax.set_title(f"{day}: {len(visit.fruit)} fruit", fontsize=9)
        ax.set_xlim(-reach, reach)
        ax.set_ylim(0, top)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
    axes[0][0].set_ylabel("height above the ground (m)")
    fig.suptitle("Fruit followed between visits (same number = same fruit)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
