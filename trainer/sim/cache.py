"""Where the simulator keeps what it builds: ``$AVNAV_CACHE/sim-v<VERSION>/...``.

Scenes, graphs, episode sets and renders are pure functions of (family, index, generator
version), so they can be cached across processes; bump ``SIM_VERSION`` whenever a generator
changes its output and old caches are simply ignored.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

SIM_VERSION = 2  # 2: diffraction corners joined where they see each other; raw SoundSpaces views


def cache_root() -> Path:
    root = os.environ.get("AVNAV_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "avnav")
    return Path(root) / f"sim-v{SIM_VERSION}"


def scene_dir(scene_id: str) -> Path:
    return cache_root() / "scenes" / scene_id


def _atomic(path: Path, write) -> None:
    """Write through a temporary file and rename, so readers never see half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def save_npz(path: Path, **arrays: np.ndarray) -> None:
    _atomic(path, lambda f: np.savez(f, **arrays))


def save_npy(path: Path, array: np.ndarray) -> None:
    _atomic(path, lambda f: np.save(f, array))


def save_json(path: Path, obj) -> None:
    _atomic(path, lambda f: f.write(json.dumps(obj).encode()))


def save_bytes(path: Path, data: bytes) -> None:
    _atomic(path, lambda f: f.write(data))
