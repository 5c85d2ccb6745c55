"""rich progress bars (as nerfstudio uses) for every step that takes more than a few seconds.

Light to import (no nerfstudio, no torch), so a command's one-line errors stay quick.
"""

from __future__ import annotations

import contextlib
import time
from typing import Iterator

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    SpinnerColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

CONSOLE = Console(width=120)


def progress_bar(transient: bool = True) -> Progress:
    """A bar with a count, elapsed and remaining time; transient (gone when done) so a summary stays clean."""
    return Progress(
        SpinnerColumn(),
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=CONSOLE,
        transient=transient,
    )


def spinner() -> Progress:
    """A spinner with a description (updated as the work goes on) and the elapsed time, for uncounted work."""
    return Progress(SpinnerColumn(), TextColumn("{task.description}"), TimeElapsedColumn(), console=CONSOLE, transient=True)


@contextlib.contextmanager
def step(description: str) -> Iterator[None]:
    """A spinner for a step without a count (e.g. one pycolmap call), then a one-line log with its time."""
    start = time.perf_counter()
    with spinner() as progress:
        progress.add_task(description, total=None)
        yield
    CONSOLE.log(f"{description}: done in {time.perf_counter() - start:.1f} s")
