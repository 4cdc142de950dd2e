"""A scratch database for a benchmark that starts the API: nothing of the user's is touched."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def scratch_api_env(prefix: str) -> Path:
    """Point this process's AVNav settings at a new SQLite database and runs folder in a temp
    folder (the 3D viewer off), before the app is created; returns the folder."""
    folder = Path(tempfile.mkdtemp(prefix=prefix))
    os.environ.update(
        AVNAV_DATABASE_URL=f"sqlite:///{folder / 'experiments.db'}",
        AVNAV_RUNS=str(folder / "runs"),
        AVNAV_VIEWER_PORT="off",
    )
    return folder
