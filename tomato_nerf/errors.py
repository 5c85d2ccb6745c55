"""The errors a user sees, and the one place they become a line on stderr and an exit code.

Library code raises ordinary exceptions (:class:`InputError`, :class:`TrainingDiverged`), so a notebook or
``except Exception`` can handle them. Only a command boundary turns them into ``error: <message>`` on
stderr and the status in :data:`EXIT_CODES`, without a traceback: :func:`exit_on_user_error` in
``tomato-nerf``'s entry point, and :func:`nerfstudio_boundary` on the methods nerfstudio's own commands
call into us (``TomatoTrainerConfig.save_config``, ``TomatoTrainer.setup`` / ``train``).
"""

from __future__ import annotations

import contextlib
import functools
import sys
from pathlib import Path
from types import FrameType
from typing import Callable, Dict, Iterator, Optional, Type, TypeVar, Union

INPUT_ERROR_EXIT_CODE = 2
TRAINING_DIVERGED_EXIT_CODE = 1


class InputError(ValueError):
    """A problem with what the user gave us (a file, a flag), not a bug.

    The message names the file, what is wrong and what to do (``path: problem -- fix``); a command
    boundary prints it as one line and exits with :data:`INPUT_ERROR_EXIT_CODE`.
    """

    def __init__(self, problem: str, path: Optional[Union[str, Path]] = None, fix: Optional[str] = None):
        self.path = Path(path) if path is not None else None
        self.problem = problem
        self.fix = fix
        parts = [f"{self.path}: {problem}" if self.path is not None else problem]
        if fix:
            parts.append(fix)
        super().__init__(" -- ".join(parts))


class TrainingDiverged(RuntimeError):
    """A loss term or a gradient became NaN/inf; the message names it, the step and the last good checkpoint."""


EXIT_CODES: Dict[Type[Exception], int] = {
    InputError: INPUT_ERROR_EXIT_CODE,
    TrainingDiverged: TRAINING_DIVERGED_EXIT_CODE,
}


@contextlib.contextmanager
def exit_on_user_error() -> Iterator[None]:
    """At a command boundary: an :class:`InputError` / :class:`TrainingDiverged` escaping the block becomes
    ``error: <message>`` on stderr and ``SystemExit`` with its code from :data:`EXIT_CODES`."""
    try:
        yield
    except tuple(EXIT_CODES) as error:
        print(f"error: {error}", file=sys.stderr, flush=True)
        raise SystemExit(next(code for kind, code in EXIT_CODES.items() if isinstance(error, kind))) from None


Method = TypeVar("Method", bound=Callable)


def _called_by_a_nerfstudio_command(frame: Optional[FrameType]) -> bool:
    """Walking out through nerfstudio's own frames, do we reach one of its commands (``nerfstudio.scripts``)?
    Any other caller (ours, a notebook, a test) on the way means a Python caller who can handle the error."""
    while frame is not None:
        module = frame.f_globals.get("__name__", "")
        if module.startswith("nerfstudio.scripts."):
            return True
        if not module.startswith("nerfstudio."):
            return False
        frame = frame.f_back
    return False


def nerfstudio_boundary(method: Method) -> Method:
    """Decorate a method nerfstudio's commands call into (``ns-train`` calls ``config.save_config()``,
    ``trainer.setup()``, ``trainer.train()``; ``ns-eval``/``ns-export``/``ns-viewer`` set up the pipeline):
    when a nerfstudio command called it, it runs under :func:`exit_on_user_error`, since nerfstudio would
    print our exception as a traceback; called from Python (our workflow, a notebook, a test) the exception
    propagates unchanged."""

    @functools.wraps(method)
    def wrapper(*args, **kwargs):
        if not _called_by_a_nerfstudio_command(sys._getframe(1)):
            return method(*args, **kwargs)
        with exit_on_user_error():
            return method(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
