"""`tomato-nerf traits RUN_OR_CLOUD --output-dir DIR`: plant height, canopy and every fruit from a coloured cloud."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Literal, Optional

import tyro
from typing_extensions import Annotated

from tomato_nerf.errors import InputError
from tomato_nerf.traits.options import TraitsOptions

OUTPUT_FILES = ("traits.json", "traits.csv", "traits.png")


@dataclass
class Traits:
    """Measure a tomato plant: height, canopy width, convex-hull volume; every fruit's centre, equatorial and polar
    diameter, volume, USDA ripeness stage and truss.

    Writes traits.json (every trait with its unit and method), traits.csv (one row per fruit) and traits.png (the
    plant from three sides, fruit numbered) to --output-dir, and export/point_cloud.ply when it exported a run's
    cloud (ns-export pointcloud, in the scene's frame). Lengths are metres / mm when the scene's
    transforms.json has a metric scale, otherwise relative units.
    """

    source: Annotated[tyro.conf.Positional[Path], tyro.conf.arg(metavar="RUN_OR_CLOUD")]
    """A coloured point cloud (.ply, e.g. ns-export pointcloud's or a synth scene's gt_points.ply), a scene folder,
    a demo / batch plant folder, or a trained run folder (the folder of its config.yml)."""
    output_dir: Path = Path("traits")
    """Folder for traits.json, traits.csv and traits.png (replaced if it holds an earlier traits output)."""
    scene: Optional[Path] = None
    """The scene (folder, transforms.json, or run folder) that gives the up axis and the metric scale, when the
    cloud does not lie in its scene folder."""
    cloud_frame: Literal["scene", "dataparser"] = "scene"
    """scene: the cloud is in transforms.json's frame (ns-export --save-world-frame True, gt_points.ply);
    dataparser: ns-export without --save-world-frame (needs a run: the input or --scene)."""
    num_points: int = 200_000
    """Points to export when a run folder has no exported cloud."""
    field_sizes: bool = True
    """When the run is known (a run or plant folder, or --scene RUN), size each fruit on its trained density, not on
    the cloud's points (whose depth depends on the angle the camera saw them at)."""
    options: Annotated[TraitsOptions, tyro.conf.arg(name="")] = field(default_factory=TraitsOptions)
    """The tuned values of every stage (traits.json records them, and its method text is written from them)."""

    def _check_output(self) -> Path:
        from tomato_nerf.checks.output_dir import check_output_dir

        target = Path(self.output_dir).expanduser().absolute()
        check_output_dir(target)
        if target.exists() and (not target.is_dir() or (any(target.iterdir()) and not (target / "traits.json").exists())):
            raise InputError("exists and does not hold an earlier traits output", path=target,
                             fix="choose an empty or new --output-dir")
        return target

    def main(self) -> dict:
        from tomato_nerf.progress import CONSOLE, spinner
        from tomato_nerf.staging import staged_dir
        from tomato_nerf.traits.frame import read_scene_frame
        from tomato_nerf.traits.sources import dataparser_to_scene, resolve_input

        given = resolve_input(Path(self.source), None if self.scene is None else Path(self.scene))
        if self.cloud_frame == "dataparser" and given.run_dir is None:
            raise InputError("--cloud-frame dataparser needs the run the cloud was exported from",
                             fix="give --scene RUN_FOLDER (the folder of its config.yml)")
        target = self._check_output()
        scene_frame = read_scene_frame(given.transforms)
        with staged_dir(target) as staging, spinner() as bar:
            task = bar.add_task("reading the cloud", total=None)
            cloud_path, named = given.cloud, str(given.cloud)
            if cloud_path is None:
                bar.update(task, description="exporting the run's point cloud (ns-export pointcloud)")
                cloud_path = _export(given.run_dir, staging / "export", self.num_points)
                named = f"{given.run_dir} (its exported cloud)"  # the staging folder is gone when the error is read
            kept = target / "export" / "point_cloud.ply" if given.cloud is None else cloud_path  # where it will lie
            source = {"input": str(self.source), "kind": given.kind, "cloud": str(kept),
                      "transforms": None if given.transforms is None else str(given.transforms),
                      "run": None if given.run_dir is None else str(given.run_dir), "cloud_frame": self.cloud_frame}
            to_scene = (lambda points: dataparser_to_scene(points, given.run_dir)) if self.cloud_frame == "dataparser" else None
            data = write_traits(cloud_path, scene_frame, staging, source, named, self.source,
                                progress=lambda message: bar.update(task, description=message), to_scene=to_scene,
                                run_dir=given.run_dir if self.field_sizes else None, options=self.options)
        print_traits(data, target, CONSOLE)
        return data


def write_traits(cloud_path: Path, scene_frame, output_dir: Path, source: dict, named: str, title_source,
                 progress: Optional[Callable[[str], None]] = None, to_scene=None, run_dir: Optional[Path] = None,
                 options: TraitsOptions = TraitsOptions()) -> dict:
    """Measure the cloud at ``cloud_path`` with ``options`` and write traits.json / traits.csv / traits.png into
    ``output_dir`` (a staging folder: the caller renames it); ``to_scene`` maps its points into the scene's frame if
    needed; with ``run_dir`` (the run the cloud came from) the fruit are sized on its trained field."""
    from tomato_nerf.traits import figure, outputs
    from tomato_nerf.traits.measure import measure_traits

    say = progress or (lambda message: None)
    points, colours, normals = _read_cloud(cloud_path)
    if to_scene is not None:
        points = to_scene(points)
        normals = None  # a frame change would have to turn them too; the traits do without
    density = None
    if run_dir is not None:
        from tomato_nerf.traits.field_density import scene_density

        say("loading the trained field")
        density = scene_density(run_dir)
    result = measure_traits(points, colours, scene_frame, source=named, progress=say, normals=normals, density=density,
                            options=options)
    say("writing traits.json, traits.csv, traits.png")
    data = outputs.traits_dict(result, source)
    outputs.write_json(output_dir / "traits.json", data)
    outputs.write_csv(output_dir / "traits.csv", result)
    figure.plot_traits(output_dir / "traits.png", result, _title(result, title_source))
    return data


def write_scene_traits(cloud: Path, scene: Path, output_dir: Path, title: str,
                       progress: Optional[Callable[[str], None]] = None, run_dir: Optional[Path] = None,
                       options: TraitsOptions = TraitsOptions()) -> dict:
    """:func:`write_traits` of a cloud in ``scene``'s frame (ns-export --save-world-frame's), with the scene folder's
    transforms.json for the up axis and the units: what the demo, the batch and the benchmarks measure."""
    from tomato_nerf.traits.frame import read_scene_frame

    output_dir.mkdir(parents=True, exist_ok=True)
    source = {"input": str(cloud), "kind": "cloud", "cloud": str(cloud)}
    return write_traits(cloud, read_scene_frame(scene / "transforms.json"), output_dir, source, str(cloud), title,
                        progress=progress, run_dir=run_dir, options=options)


def _read_cloud(path: Path):
    from tomato_nerf.point_cloud_io import read_ply

    try:
        cloud = read_ply(path)
    except (ValueError, RuntimeError, OSError):
        raise InputError("not a readable PLY point cloud", path=path, fix="give a PLY file with x, y, z and colours") from None
    return cloud.points, cloud.colors, cloud.attributes.get("normals")


def _export(run_dir: Path, output_dir: Path, num_points: int) -> Path:
    from tomato_nerf import workflow
    from tomato_nerf.traits.sources import run_method

    # only our methods output normals (as the demo and the batch decide); others get open3d's
    model_normals = run_method(run_dir / "config.yml").startswith("tomato-nerf")
    try:
        return workflow.export_point_cloud(run_dir / "config.yml", output_dir, num_points=num_points, model_normals=model_normals)
    except SystemExit as error:  # nerfstudio's exporter exits on what it cannot do
        raise InputError(f"ns-export pointcloud could not export this run (exit {error.code})", path=run_dir) from None


def _title(result, source: Path) -> str:
    units = result.scene.units
    unit = f"metric ({units.source} scale)" if units.metric else "relative units (no metric scale)"
    return f"{source}: {len(result.fruit)} fruit, height {result.shape.height:.3g} {units.length_unit}; {unit}"


def print_traits(data: dict, target: Path, console) -> None:
    from rich.table import Table

    plant = data["plant"]
    metric = data["units"]["metric"]
    table = Table(title=f"plant traits ({'metric' if metric else 'relative units'})")
    table.add_column("trait")
    table.add_column("value", justify="right")
    for key, value in plant.items():
        table.add_row(key.replace("_", " "), f"{value:.4g}")
    table.add_row("fruit", str(data["fruit_count"]))
    table.add_row("trusses", str(data["truss_count"]))
    for stage, count in data["fruit_by_usda_stage"].items():
        table.add_row(f"  {stage}", str(count))
    console.print(table)
    console.print(f"traits written to {target}/ ({', '.join(OUTPUT_FILES)})")
