"""``tomato-nerf demo``: the main job on the built-in synthetic tomato scene, in a few CPU minutes.

synth -> ns-train tomato-nerf-fast -> ns-eval -> ns-export pointcloud -> compare with the true surface
-> a short report (``report.md`` + ``report.json``). Everything is written under a temporary folder and
moved to ``output_dir`` at the end, so an interrupted demo leaves nothing half-written.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from rich.table import Table

from tomato_nerf.checks.output_dir import check_output_dir
from tomato_nerf.errors import InputError
from tomato_nerf.progress import CONSOLE, progress_bar
from tomato_nerf.staging import retarget_paths, staged_dir
from tomato_nerf.traits.scoring import traits_against_truth


@dataclass
class Demo:
    """Reconstruct the built-in synthetic tomato plant and report image and geometry accuracy."""

    output_dir: Path = Path("demo_output")
    """Where the scene, the trained model, the point cloud and the report go (replaced if it holds an earlier demo)."""
    kind: Literal["tomato", "cherry"] = "tomato"
    """Which synthetic plant."""
    views: int = 48
    """Camera views on the orbit (every 8th is held out for testing)."""
    res: int = 64
    """Image size in pixels."""
    method: str = "tomato-nerf-fast"
    """Registered method to train."""
    iterations: int = 400
    """Training iterations."""
    rays_per_batch: int = 2048
    """Rays per training step."""
    max_minutes: float = 4.0
    """Wall-clock cap on training."""
    seed: int = 0
    """Seed of the synthetic plant."""
    num_points: int = 30_000
    """Points in the exported cloud (a 64 px scene has ~40k plant pixels: more only resamples them)."""

    def _check(self) -> Path:
        if self.views < 8 or self.res < 16 or self.iterations < 1 or self.rays_per_batch < 1 or self.num_points < 100:
            raise InputError(
                "--views >= 8, --res >= 16, --iterations >= 1, --rays-per-batch >= 1 and --num-points >= 100 are needed"
            )
        from nerfstudio.configs.method_configs import all_methods

        if self.method not in all_methods:
            raise InputError(f"unknown method {self.method!r}", fix=f"use one of {', '.join(sorted(all_methods))}")
        target = self.output_dir.resolve()
        check_output_dir(target)  # a file in the way, or no write permission: said before any work
        if target.exists() and any(target.iterdir()) and not (target / "report.json").exists():
            raise InputError(
                "exists and does not hold an earlier demo", path=target, fix="choose an empty or new --output-dir"
            )
        parent = target.parent
        parent.mkdir(parents=True, exist_ok=True)
        if not os.access(parent, os.W_OK):
            raise InputError("is not writable", path=parent, fix="choose another --output-dir")
        return target

    def main(self) -> None:
        target = self._check()
        with staged_dir(target) as staging:
            report = self._run(staging)
            retarget_paths(staging, target, ("report.json", "report.md", "traits.json"))
            from tomato_nerf.workflow import retarget_run_configs

            retarget_run_configs(staging, target)
        self._print(report, target)

    def _run(self, work: Path) -> dict:
        from tomato_nerf import workflow
        from tomato_nerf.synth import make_scene

        stages = ["synthetic scene", "training", "evaluation", "point cloud export", "comparison with the truth", "plant traits"]
        timings = {}
        with progress_bar(transient=False) as progress:
            task = progress.add_task("demo", total=len(stages))

            def stage(name: str) -> None:
                timings[name] = time.perf_counter()
                progress.update(task, description=f"demo: {name}")

            stage("synthetic scene")
            scene = make_scene(work / "scene", kind=self.kind, views=self.views, res=self.res, seed=self.seed)
            progress.advance(task)
            stage("training")
            config = workflow.method_trainer_config(
                self.method, scene.path, work / "runs", self.iterations, self.max_minutes * 60, self.rays_per_batch
            )
            trained = workflow.train(config)
            progress.advance(task)
            stage("evaluation")
            image_metrics = workflow.evaluate(trained.config_path, work / "eval.json")
            progress.advance(task)
            stage("point cloud export")
            cloud = workflow.export_point_cloud(trained.config_path, work / "export", num_points=self.num_points)
            progress.advance(task)
            stage("comparison with the truth")
            cloud_metrics = workflow.cloud_accuracy(cloud, scene.path / "gt_points.ply", work / "compare", sor_neighbors=20)
            progress.advance(task)
            stage("plant traits")
            say = lambda message: progress.update(task, description=f"demo: {message}")  # noqa: E731
            traits = traits_against_truth(cloud, scene.path, work / "traits", "demo plant", say, trained.config_path.parent)
            progress.advance(task)
        ends = list(timings.values())[1:] + [time.perf_counter()]
        seconds = {name: round(end - start, 1) for (name, start), end in zip(timings.items(), ends)}
        pred_to_truth = cloud_metrics["pred_to_ref"]
        report = {
            "scene": {"kind": self.kind, "views": self.views, "res": self.res, "plant_height_m": scene.plant_height},
            "method": self.method,
            "steps": trained.steps,
            "seconds": seconds,
            "peak_rss_mib": round(workflow.peak_rss_mib(), 1),
            "image_metrics": image_metrics,
            "cloud_to_truth_mm": {k: pred_to_truth[k] for k in ("mean", "std", "median", "p90")},
            "cloud_to_truth_mean_percent_of_height": 100 * pred_to_truth["mean"] / 1000 / scene.plant_height,
            "fscore": cloud_metrics["fscore"],
            "traits": traits,
            "files": {
                "config": str(trained.config_path),
                "point_cloud": str(cloud),
                "error_cloud": str(work / "compare" / "error_cloud.ply"),
                "error_views": str(work / "compare" / "error_views.png"),
                **(
                    {"traits_table": str(work / "traits" / "traits.csv"), "traits_picture": str(work / "traits" / "traits.png")}
                    if "measured" in traits
                    else {}
                ),
            },
        }
        (work / "report.json").write_text(json.dumps(report, indent=1))
        (work / "report.md").write_text(self._markdown(report))
        return report

    @staticmethod
    def _markdown(report: dict) -> str:
        m, c = report["image_metrics"], report["cloud_to_truth_mm"]
        lines = [
            f"# Tomato-NeRF demo: {report['method']} on the synthetic {report['scene']['kind']} scene",
            "",
            f"{report['scene']['views']} views at {report['scene']['res']} px, {report['steps']} steps; "
            + ", ".join(f"{stage} {seconds:.0f} s" for stage, seconds in report["seconds"].items()),
            "",
            "| PSNR | SSIM | LPIPS | cloud->truth mean (mm) | std (mm) | mean / plant height |",
            "|---|---|---|---|---|---|",
            f"| {m.get('psnr', float('nan')):.2f} | {m.get('ssim', float('nan')):.3f} | "
            f"{m.get('lpips', float('nan')):.3f} | {c['mean']:.1f} | {c['std']:.1f} | "
            f"{report['cloud_to_truth_mean_percent_of_height']:.2f}% |",
            "",
            "PSNR/SSIM/LPIPS: held-out views, mean over the scales 1, 1/2, 1/4, 1/8. Cloud: `ns-export pointcloud` "
            "(world frame) against the true surface, after SOR.",
            "",
            *_traits_markdown(report["traits"]),
            *(f"- {name.replace('_', ' ')}: `{path}`" for name, path in report["files"].items()),
        ]
        return "\n".join(lines) + "\n"

    @staticmethod
    def _print(report: dict, target: Path) -> None:
        table = Table(title=f"Tomato-NeRF demo ({report['method']}, {report['steps']} steps)")
        for column in ("PSNR", "SSIM", "LPIPS", "cloud->truth mean", "std", "% of height"):
            table.add_column(column)
        m, c = report["image_metrics"], report["cloud_to_truth_mm"]
        table.add_row(
            f"{m.get('psnr', float('nan')):.2f} dB", f"{m.get('ssim', float('nan')):.3f}",
            f"{m.get('lpips', float('nan')):.3f}", f"{c['mean']:.1f} mm", f"{c['std']:.1f} mm",
            f"{report['cloud_to_truth_mean_percent_of_height']:.2f}%",
        )
        CONSOLE.print(table)
        traits = report["traits"]
        if "measured" in traits:
            from tomato_nerf.traits.command import print_traits

            print_traits(traits["measured"], target / "traits", CONSOLE)
            score = traits["against_truth"]
            CONSOLE.print(
                f"against the truth: {score['matched']} of {score['true_count']} fruit found "
                f"({score['found_count']} reported), height error {100 * score['height_error']:.1f}%; "
                f"picture: {target / 'traits' / 'traits.png'}"
            )
        else:
            CONSOLE.print(f"[yellow]plant traits: {traits['error']}[/yellow]")
        CONSOLE.print(f"report: {target / 'report.md'}")


def _traits_markdown(traits: dict) -> list:
    """The demo report's traits section: what was measured and how it compares with the synthetic truth."""
    if "measured" not in traits:
        return ["## Plant traits", "", f"Not measured: {traits['error']}", ""]
    data, score = traits["measured"], traits["against_truth"]
    plant = data["plant"]
    diameter = score["median_equatorial_diameter_error"]
    lines = [
        "## Plant traits (`tomato-nerf traits` on the exported cloud)",
        "",
        "| trait | measured | against the synthetic truth |",
        "|---|---|---|",
        f"| height | {plant.get('height_m', float('nan')):.3f} m | error {100 * score['height_error']:.1f}% |",
        f"| fruit | {data['fruit_count']} | {score['matched']} of {score['true_count']} matched "
        f"(precision {score['precision']:.2f}, recall {score['recall']:.2f}) |",
        f"| median fruit diameter error | | {'-' if diameter is None else f'{100 * diameter:.1f}%'} |",
        "",
        "| fruit | truss | equatorial diameter (mm) | polar diameter (mm) | USDA stage |",
        "|---|---|---|---|---|",
    ]
    for fruit in data["fruit"]:
        lines.append(
            f"| {fruit['fruit']} | {fruit['truss']} | {fruit.get('equatorial_diameter_mm', float('nan')):.1f} | "
            f"{fruit.get('polar_diameter_mm', float('nan')):.1f} | {fruit['usda_stage']} |"
        )
    return lines + ["", "![traits](traits/traits.png)", ""]
