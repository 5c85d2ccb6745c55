"""The `tomato-nerf` command: what nerfstudio lacks (synth, process-data, compare, traits, growth, demo, batch).

Each subcommand is a dataclass with a ``main()`` method living next to the code it drives; this
module only gathers them into tyro subcommands; it is the command boundary where an :class:`InputError`
(exit 2) or a :class:`TrainingDiverged` (exit 1, the demo trains) becomes one line on stderr.
"""

from __future__ import annotations

import sys
from typing import Union

import tyro
from typing_extensions import Annotated

from tomato_nerf.errors import exit_on_user_error


def _commands():
    # Imported here so `tomato-nerf --help` stays cheap to load relative to a full nerfstudio import.
    from tomato_nerf.batch.command import Batch
    from tomato_nerf.capture.command import ProcessData
    from tomato_nerf.demo import Demo
    from tomato_nerf.geometry.command import Compare
    from tomato_nerf.synth.command import Synth
    from tomato_nerf.traits.command import Traits
    from tomato_nerf.traits.growth_command import Growth

    return Union[
        Annotated[Synth, tyro.conf.subcommand(name="synth")],
        Annotated[ProcessData, tyro.conf.subcommand(name="process-data")],
        Annotated[Compare, tyro.conf.subcommand(name="compare")],
        Annotated[Traits, tyro.conf.subcommand(name="traits")],
        Annotated[Growth, tyro.conf.subcommand(name="growth")],
        Annotated[Demo, tyro.conf.subcommand(name="demo")],
        Annotated[Batch, tyro.conf.subcommand(name="batch")],
    ]


def entrypoint() -> None:
    from tomato_nerf.metrics.fetch_weights import use_own_hub_dir

    # Our process: torch hub reads the project's folder (LPIPS' AlexNet, also for a nerfacto run given to traits).
    use_own_hub_dir()
    try:
        with exit_on_user_error():
            tyro.cli(_commands()).main()
    except KeyboardInterrupt:
        print("interrupted: nothing was left half-written", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    entrypoint()
