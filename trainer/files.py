"""Writing a run's files: whole or not at all, and saying in one line what stopped a write.

A full disk and a run folder removed under a running run are faults of the run's surroundings,
not of its code: they raise ``RunFault`` with a message that names the path (and the bytes
free), where the OS says "[Errno 28] No space left on device" without a path and torch
"unexpected pos 64 vs 0"; a write that fails leaves no temporary file behind.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
from collections.abc import Iterator
from pathlib import Path


class RunFault(RuntimeError):
    """A run cannot go on for a reason outside it; the message says it all (no traceback)."""


def free_bytes(path: str | Path) -> int:
    """Bytes free to this user on the disk under ``path`` (its nearest existing folder)."""
    folder = Path(path)
    while not folder.is_dir() and folder.parent != folder:
        folder = folder.parent
    return shutil.disk_usage(folder).free


def no_space(path: str | Path) -> str:
    """The message of a full disk, for a run folder's files and the database alike."""
    return f"no space left on device: {path} ({free_bytes(path):,} bytes free)"


def explained(exc: OSError, path: Path, run_dir: Path) -> BaseException:
    """What a failed write of ``path`` in the run folder ``run_dir`` means: a RunFault for a
    full disk or a removed run folder, else ``exc`` itself."""
    if exc.errno == errno.ENOSPC:
        return RunFault(no_space(path))
    if not run_dir.is_dir():
        return RunFault(f"the run folder {run_dir} was removed while training")
    return exc


@contextlib.contextmanager
def explaining(path: Path, run_dir: Path) -> Iterator[None]:
    """Writes of ``path`` inside, their OSErrors said as ``explained`` says them."""
    try:
        yield
    except OSError as exc:
        fault = explained(exc, path, run_dir)
        if fault is exc:
            raise
        raise fault from exc


def write_atomic(path: Path, data: bytes | memoryview | str, run_dir: Path) -> None:
    """Write ``data`` through a temporary file and rename it, so that a kill never leaves half
    a file; a failed write removes the temporary file."""
    tmp = path.with_suffix(".tmp")
    with explaining(path, run_dir):
        try:
            with open(tmp, "w" if isinstance(data, str) else "wb") as f:
                f.write(data)
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
