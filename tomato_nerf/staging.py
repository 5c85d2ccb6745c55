"""Write an output beside its target and move it into place only when it is complete.

Every command that writes a folder or a file goes through these two context managers, so an
interrupted or failed run (Ctrl-C included) leaves the previous output as it was, never a
half-written one. The staging name is hidden (``.{name}.partial-XXXX``) and lies in the target's
folder, so the final ``os.replace`` is a rename on one file system.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator, Optional, Sequence


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (a no-op where folders cannot be opened, e.g. Windows)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def staged_dir(target: Path, overwrite: bool = True) -> Iterator[Path]:
    """Yields a fresh hidden folder beside target ('.{name}.partial-XXXX'); on normal exit it replaces target
    (an existing target is moved aside then removed); on any exception (Ctrl-C included) it is removed.

    With ``overwrite=False`` an existing ``target`` raises ``FileExistsError`` before anything is written.
    """
    target = Path(target).resolve()  # a symlinked output: replace what it points to
    if not overwrite and target.exists():
        raise FileExistsError(f"{target} exists")
    target.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{target.name}.partial-", dir=target.parent))
    os.chmod(staging, 0o777 & ~_umask())  # mkdtemp makes it 0700; the output gets a plain folder's mode
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    try:
        if not overwrite and target.exists():
            raise FileExistsError(f"{target} appeared while it was being written")
        aside = None
        if target.exists() or target.is_symlink():
            # os.replace cannot put a folder over a non-empty one: move the old one out of the way first.
            aside = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent)) / target.name
            os.replace(target, aside)
        os.replace(staging, target)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    _fsync_dir(target.parent)
    if aside is not None:
        if aside.is_dir() and not aside.is_symlink():
            shutil.rmtree(aside.parent, ignore_errors=True)
        else:
            aside.unlink()
            aside.parent.rmdir()


@contextlib.contextmanager
def staged_file(target: Path, staging_dir: Optional[Path] = None) -> Iterator[Path]:
    """Yields a temporary path ('.{name}.partial-XXXX' in staging_dir or target's folder); on normal exit the
    file is fsynced and os.replace'd onto target; on any exception it is unlinked.

    The temporary name ends with ``target``'s suffix (``.{name}.partial-XXXX.ply``), because writers
    such as open3d and PIL choose the format from it. ``staging_dir`` must be on ``target``'s file system.
    """
    target = Path(target).resolve()  # a symlinked output: replace what it points to
    folder = Path(staging_dir).absolute() if staging_dir is not None else target.parent
    folder.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{target.name}.partial-", suffix=target.suffix, dir=folder)
    os.close(fd)
    temporary = Path(name)
    os.chmod(temporary, 0o666 & ~_umask())  # mkstemp makes it 0600; the output gets a plain file's mode
    try:
        yield temporary
        with open(temporary, "rb+") as written:
            os.fsync(written.fileno())
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(temporary, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            temporary.unlink()
        raise
    _fsync_dir(target.parent)


def retarget_paths(staging: Path, target: Path, names: Sequence[str]) -> None:
    """In the files under ``staging`` called one of ``names``, write ``target`` where ``staging``'s path stands.

    For work done inside :func:`staged_dir`: nerfstudio's run ``config.yml`` (and our reports) record absolute
    paths, which must name the folder the work is moved to, not the staging folder (its name is unique, so
    replacing the string is safe). Call it last, inside the ``with`` block.
    """
    old, new = str(Path(staging).resolve()), str(Path(target).resolve())
    for name in names:
        for path in Path(staging).rglob(name):
            path.write_text(path.read_text().replace(old, new))
