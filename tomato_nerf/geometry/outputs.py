"""Write a comparison's files (metrics.json, metrics.md, error_cloud.ply, error_views.png,
error_histogram.png) so that an interrupted run leaves nothing half-written."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Callable, Dict

from tomato_nerf.errors import InputError
from tomato_nerf.geometry.compare import ComparisonResult
from tomato_nerf.geometry.figures import plot_error_histogram, plot_error_views
from tomato_nerf.geometry.io import write_error_ply
from tomato_nerf.geometry.normalization import DEFINITION
from tomato_nerf.staging import staged_dir, staged_file

REPORT_FILES = ("metrics.json", "metrics.md", "error_cloud.ply", "error_views.png", "error_histogram.png")


def _fmt(value: float) -> str:
    return f"{value:.4g}"


def to_markdown(result: ComparisonResult) -> str:
    """A short markdown report: distance table, F-scores, alignment, and how the numbers were made."""
    unit = result.distance_unit
    a, b = result.pred_to_ref, result.ref_to_pred
    mode = "**normalized**" if result.normalization is not None else "absolute"
    lines = [
        "# Point cloud comparison",
        "",
        f"- prediction: `{result.pred_path}`" if result.pred_path else "- prediction: (array)",
        f"- reference: `{result.ref_path}`" if result.ref_path else "- reference: (array)",
        f"- mode: {mode}; distances in **{unit}**",
        f"- paper's metric (average distance ± standard deviation, prediction → reference): "
        f"**{_fmt(a.mean)} ± {_fmt(a.std)} {unit}**",
    ]
    if result.normalization is not None:
        lines.append(f"- normalization: {DEFINITION}")
        if result.input_to_mm is not None:
            diagonal_mm = result.normalization.diagonal * result.input_to_mm
            lines.append(
                f"  (reference diagonal = {_fmt(diagonal_mm)} mm, so the paper's metric is "
                f"{_fmt(a.mean * diagonal_mm)} ± {_fmt(a.std * diagonal_mm)} mm at the reference's scale)"
            )
    lines += [
        "",
        f"| statistic [{unit}] | prediction → reference | reference → prediction |",
        "|---|---|---|",
    ]
    for name in ("mean", "std", "median", "p90", "p95", "max", "rms"):
        lines.append(f"| {name} | {_fmt(getattr(a, name))} | {_fmt(getattr(b, name))} |")
    lines.append(f"| points | {a.count} | {b.count} |")
    lines += ["", f"Chamfer distance (mean of both means): **{_fmt(result.chamfer)} {unit}**", ""]
    lines += [
        f"| threshold [{unit}] | × ref. diagonal | precision | recall | F-score |",
        "|---|---|---|---|---|",
    ]
    for s in result.fscores:
        lines.append(
            f"| {_fmt(s.threshold)} | {_fmt(s.threshold_fraction_of_diagonal)} | {s.precision:.3f} | {s.recall:.3f} | {s.fscore:.3f} |"
        )
    al = result.alignment
    lines += [
        "",
        f"Alignment: **{al.method}**" + (f" (start: {al.start})" if al.method != "none" else ""),
        f"- scale {_fmt(al.scale)} (times --scale {_fmt(result.user_scale)}), rotation {_fmt(al.to_dict()['rotation_angle_deg'])}°, "
        f"fitness {result.fitness:.3f} (harmonic mean of the shares of predicted {result.fitness_shares[0]:.3f} and reference {result.fitness_shares[1]:.3f} points within {_fmt(result.fitness_threshold)} {unit} of the other cloud)",
        "- transform from the prediction file's coordinates to the reference frame:",
        "",
        "```",
        *("  ".join(f"{v: .6g}" for v in row) for row in result.total_transform),
        "```",
        "",
        "Points: " + ", ".join(f"{k} {v}" for k, v in result.point_counts.items()),
        "",
        f"Distances are CloudCompare-style C2C (nearest neighbour, no surface model); std is ddof=0. "
        f"SOR: {result.options.sor_neighbors} neighbours, {result.options.sor_std:g} std. "
        f"Colours: green 0 → red at {_fmt(result.colour_max)} {unit}.",
        "",
    ]
    return "\n".join(lines)


def _file_writers(result: ComparisonResult) -> Dict[str, Callable[[Path], None]]:
    unit = "normalized: × reference diagonal" if result.normalization is not None else result.distance_unit
    return {
        "metrics.json": lambda p: p.write_text(json.dumps(result.to_dict(), indent=2) + "\n"),
        "metrics.md": lambda p: p.write_text(to_markdown(result)),
        "error_cloud.ply": lambda p: write_error_ply(p, result.pred_points, result.colours(), result.pred_to_ref_distances),
        "error_views.png": lambda p: plot_error_views(p, result.pred_points, result.pred_to_ref_distances, result.colour_max, unit),
        "error_histogram.png": lambda p: plot_error_histogram(
            p, result.pred_to_ref_distances, result.ref_to_pred_distances, result.colour_max, unit
        ),
    }


def write_report(result: ComparisonResult, output_dir: Path) -> Dict[str, Path]:
    """Write all report files into ``output_dir``, all or none of them.

    A new ``output_dir`` is staged whole and appears by one rename (:func:`staged_dir`); an existing one
    receives each file by ``os.replace`` once all are written (:func:`staged_file`), so other files in it are kept.
    """
    output_dir = Path(output_dir)
    if output_dir.exists() and not output_dir.is_dir():
        raise InputError("output path exists and is not a folder", path=output_dir)
    writers = _file_writers(result)
    if not output_dir.exists():
        with staged_dir(output_dir) as staging:
            for name, write in writers.items():
                write(staging / name)
    else:
        with contextlib.ExitStack() as staged:  # an error in any writer unlinks every staged file
            for name, write in writers.items():
                write(staged.enter_context(staged_file(output_dir / name)))
    return {name: output_dir / name for name in REPORT_FILES}
