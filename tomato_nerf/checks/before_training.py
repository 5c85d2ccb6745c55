"""What ``ns-train`` checks before it writes anything, and the same checks on a scene a command has just written.

The output folder (:mod:`.output_dir`), then the scene's files (:mod:`.scene_files`), then whether their content
can be learned (:mod:`.scene_content`, whose warnings are logged). ``process-data`` and ``synth`` run
:func:`check_written_scene` on their staged output, so they never write a scene ns-train refuses.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, List, Sequence

from tomato_nerf.checks.output_dir import check_output_dir
from tomato_nerf.checks.scene_content import check_scene_content
from tomato_nerf.checks.scene_files import validate_scene
from tomato_nerf.errors import InputError


def validate_training_inputs(config: Any) -> None:
    """Checks for an ``ns-train`` config before anything is written: the output folder, then the scene.

    Meant for ``TrainerConfig.save_config`` (the first thing ``ns-train`` writes), so that a bad scene
    leaves no half-made run folder behind. Only nerfstudio-data scenes are checked: first the files
    (:func:`~.scene_files.validate_scene`), then whether their content can be learned
    (:func:`~.scene_content.check_scene_content`, whose warnings are logged).
    """
    check_output_dir(config.output_dir)
    datamanager = config.pipeline.datamanager
    data = getattr(datamanager, "data", None)
    dataparser = getattr(datamanager, "dataparser", None)
    if data is None and dataparser is not None:
        data = getattr(dataparser, "data", None)
    if data is not None and reads_nerfstudio_data(dataparser):
        validate_scene(data, check_points=bool(getattr(dataparser, "load_3D_points", False)))
        log_warnings(check_scene_content(data, dataparser))


def reads_nerfstudio_data(dataparser_config: Any) -> bool:
    """True for nerfstudio's ``NerfstudioDataParserConfig`` (the dataparser that reads transforms.json)."""
    from nerfstudio.data.dataparsers.nerfstudio_dataparser import NerfstudioDataParserConfig

    return isinstance(dataparser_config, NerfstudioDataParserConfig)


def check_written_scene(scene_dir: Path, output: Path, fatal: bool = True, console: Any = None) -> List[str]:
    """What ``ns-train`` checks (files, then content), on a scene a command has just staged in ``scene_dir``.

    A problem is an :class:`InputError` naming ``output`` (``fatal``; nothing is written), or (not ``fatal``)
    a warning saying ns-train will refuse the scene. Warnings are logged and returned."""
    try:
        validate_scene(scene_dir, check_points=True)
        warnings = check_scene_content(scene_dir)
    except InputError as error:
        where = error.path.relative_to(scene_dir) if error.path and error.path.is_relative_to(scene_dir) else None
        problem = f"{where}: {error.problem}" if where else error.problem
        if fatal:
            raise InputError(f"the scene would not train: {problem}", path=output, fix=error.fix) from error
        warnings = [f"ns-train will refuse this scene: {problem}" + (f" -- {error.fix}" if error.fix else "")]
    log_warnings(warnings, console)
    return warnings


def log_warnings(warnings: Sequence[str], console: Any = None) -> None:
    """Each warning as one yellow log line (nerfstudio's CONSOLE unless another is given)."""
    from rich.markup import escape

    if console is None:
        from nerfstudio.utils.rich_utils import CONSOLE as console
    for warning in warnings:
        console.log(f"[yellow]warning: {escape(warning)}[/yellow]")
