"""`tomato-nerf compare PRED REF --output-dir OUT`: the paper's CloudCompare evaluation as one command."""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

import tyro
from typing_extensions import Annotated

from tomato_nerf.checks.output_dir import check_output_dir
from tomato_nerf.geometry.compare import CompareOptions, ComparisonResult
from tomato_nerf.geometry.compare_files import compare_files


@dataclass(kw_only=True)
class Compare(CompareOptions):
    """Compare a predicted point cloud with a reference scan (SOR, alignment, C2C distances, error colours).

    Writes metrics.json, metrics.md, error_cloud.ply, error_views.png and error_histogram.png to --output-dir.
    """

    pred: Annotated[tyro.conf.Positional[Path], tyro.conf.arg(metavar="PRED")]
    """Predicted point cloud (.ply/.pcd/.xyz), e.g. from ns-export pointcloud."""
    ref: Annotated[tyro.conf.Positional[Path], tyro.conf.arg(metavar="REF")]
    """Reference cloud (e.g. a LiDAR / scanner scan)."""
    output_dir: Path
    """Folder for the report files (created, or updated file by file if it exists)."""

    def options(self) -> CompareOptions:
        return CompareOptions(**{f.name: getattr(self, f.name) for f in fields(CompareOptions)})

    def main(self) -> ComparisonResult:
        from tomato_nerf.progress import spinner

        check_output_dir(self.output_dir)  # before the (slow) comparison, not after it

        with spinner() as bar:
            task = bar.add_task("comparing", total=None)
            result = compare_files(
                self.pred, self.ref, self.output_dir, self.options(),
                progress=lambda message: bar.update(task, description=message),
            )
        print_summary(result, self.output_dir)
        return result


def print_summary(result: ComparisonResult, output_dir: Path) -> None:
    """A short rich table of the main numbers."""
    from rich.console import Console
    from rich.table import Table

    unit = result.distance_unit
    table = Table(title=f"prediction vs reference ({'normalized' if result.normalization else 'absolute'}, {unit})")
    table.add_column("statistic")
    table.add_column("pred → ref", justify="right")
    table.add_column("ref → pred", justify="right")
    for name in ("mean", "std", "median", "p95", "max"):
        table.add_row(name, f"{getattr(result.pred_to_ref, name):.4g}", f"{getattr(result.ref_to_pred, name):.4g}")
    table.add_row("chamfer", f"{result.chamfer:.4g}", "")
    for score in result.fscores:
        table.add_row(f"F@{score.threshold:.3g}", f"{score.fscore:.3f}", f"P {score.precision:.3f} / R {score.recall:.3f}")
    if result.alignment.method != "none":
        table.add_row("alignment", f"{result.alignment.method}, scale {result.alignment.scale:.4g}", f"fitness {result.fitness:.3f}")
    console = Console()
    console.print(table)
    console.print(f"report written to {output_dir}/ (metrics.json, metrics.md, error_cloud.ply, error_views.png, error_histogram.png)")


def run(argv=None) -> None:
    """Parse ``argv`` as the compare subcommand's flags and run it; InputError -> one line, exit 2."""
    from tomato_nerf.errors import exit_on_user_error

    command = tyro.cli(Compare, args=argv)
    with exit_on_user_error():
        command.main()


if __name__ == "__main__":
    run()
