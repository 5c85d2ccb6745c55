"""The `tomato-nerf` command: what nerfstudio lacks (synth, process-data, compare, demo).

Each subcommand is a dataclass with a ``main()`` method living next to the code it drives; this
module only gathers them into tyro subcommands and turns :class:`InputError` into one line + exit 2.
"""

from __future__ import annotations

import sys
from typing import Union

import tyro
from typing_extensions import Annotated

from tomato_nerf.errors import INPUT_ERROR_EXIT_CODE, InputError


def _commands():
    # Imported here so `tomato-nerf --help` stays cheap to load relative to a full nerfstudio import.
    from tomato_nerf.capture.command import ProcessData
    from tomato_nerf.demo import Demo
    from tomato_nerf.geometry.command import Compare
    from tomato_nerf.synth.command import Synth

    return Union[
        Annotated[Synth, tyro.conf.subcommand(name="synth")],
        Annotated[ProcessData, tyro.conf.subcommand(name="process-data")],
        Annotated[Compare, tyro.conf.subcommand(name="compare")],
        Annotated[Demo, tyro.conf.subcommand(name="demo")],
    ]


def entrypoint() -> None:
    command = tyro.cli(_commands())
    try:
        command.main()
    except InputError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(INPUT_ERROR_EXIT_CODE)
    except KeyboardInterrupt:
        print("interrupted: nothing was left half-written", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    entrypoint()
