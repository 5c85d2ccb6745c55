"""The one error type a user sees: a bad input, said in one line, exit code 2."""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Union

INPUT_ERROR_EXIT_CODE = 2


class InputError(SystemExit):
    """A problem with what the user gave us (a file, a flag), not a bug.

    The message names the file, what is wrong and what to do; the CLI prints it as one line and
    exits with :data:`INPUT_ERROR_EXIT_CODE`, without a traceback. It is a SystemExit so that raised
    inside nerfstudio's own commands (``ns-train`` setting up our datamanager) it also ends the program
    with that one line and a non-zero status instead of a traceback.
    """

    def __init__(self, problem: str, path: Optional[Union[str, Path]] = None, fix: Optional[str] = None):
        self.path = Path(path) if path is not None else None
        self.problem = problem
        self.fix = fix
        parts = [f"{self.path}: {problem}" if self.path is not None else problem]
        if fix:
            parts.append(fix)
        super().__init__(" -- ".join(parts))
