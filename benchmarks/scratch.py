"""Scratch folders for benchmarks: nothing of the user's is touched, nothing is left behind.

A benchmark's run folders, caches and databases go into ``scratch_folder``s, which are removed
when the process exits (normally or by an exception; a killed one leaves its folder in the
system's temp folder): runs by hand left hundreds of MB each in /tmp before.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from pathlib import Path


def scratch_folder(prefix: str) -> Path:
    """A new temp folder, removed with everything in it when this process exits."""
    folder = Path(tempfile.mkdtemp(prefix=prefix))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    return folder


def scratch_api_env(prefix: str) -> Path:
    """Point this process's AVNav settings at a new SQLite database and runs folder in a
    scratch folder (the 3D viewer off), before the app is created; returns the folder."""
    folder = scratch_folder(prefix)
    os.environ.update(
        AVNAV_DATABASE_URL=f"sqlite:///{folder / 'experiments.db'}",
        AVNAV_RUNS=str(folder / "runs"),
        AVNAV_VIEWER_PORT="off",
    )
    return folder
