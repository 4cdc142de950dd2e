"""Spectrogram tables on disk, so a fresh process or a resumed run does not pay first visits again.

A first visit of (goal, sound, node, heading) costs ~6 ms of RIR, convolution and STFT on a
2-core CPU, and training on procedural scenes meets a new goal every episode, so a fresh
process spends most of its time there (docs/BENCHMARKS.md). Each (scene, goal, sound) table
is one file under ``$AVNAV_CACHE/sim-v<N>/spectra/``: a header, the mask of the entries it
holds and the float32 spectrograms at full size, written sparsely (entries not held are holes
that take no disk). Values are the computed ones bit for bit, so observations never depend on
what was cached.

* Safe with several processes: a file is written whole to a temporary name and renamed, and
  a process reads its tables through a private copy-on-write map, so a table replaced or
  deleted under it stays valid. Two processes saving the same table at once lose at most the
  entries of one of them (computed again when needed), never correctness.
* Versioned: under the simulator version's folder, with a format tag in every header; files
  of another format are ignored (and replaced when saved).
* Size-capped: ``$AVNAV_SPECTRA_GB`` (default 40) caps the disk all tables take; beyond it the
  least recently used files are deleted. ``0`` turns the store off.
"""

from __future__ import annotations

import os
import struct
import tempfile
import time
import zlib
from pathlib import Path

import numpy as np

from .cache import cache_root

MAGIC = b"AVNSPEC1"
_HEAD = struct.Struct("<8sIIII")  # magic, nodes, an entry's shape ((F, T, C); a RIR's (2, fs, 1))
PAGE = 4096
BUDGET_ENV = "AVNAV_SPECTRA_GB"
DEFAULT_GB = 40.0
SCAN_EVERY_S = 30.0  # the cap is enforced at most this often (a scan stats every file)
_last_scan = 0.0


def budget_bytes() -> int:
    value = os.environ.get(BUDGET_ENV, "")
    try:
        gb = float(value) if value else DEFAULT_GB
    except ValueError:
        raise ValueError(f"${BUDGET_ENV}={value!r} must be a number of GB (0 = off)") from None
    if gb < 0:
        raise ValueError(f"${BUDGET_ENV}={value!r} must be >= 0 (0 = off)")
    return int(gb * 2**30)


def root() -> Path:
    return cache_root() / "spectra"


def table_path(dataset: str, source: str, scene_id: str, goal: int, sound: str) -> Path:
    """Where the table of (scene, goal, sound) lives; dataset names and sound folders may be
    paths, so they become a short checksum."""
    tag = f"{zlib.crc32(f'{dataset}|{source}'.encode()):08x}"
    return root() / tag / scene_id / sound / f"{goal}.spec"


def rir_table_path(dataset: str, scene_id: str, goal: int) -> Path:
    """Where the RIR table of (scene, goal) lives (audio_tables.py): beside the spectrogram
    tables and under the same cap; RIRs do not depend on the sounds."""
    return root() / f"rirs-{zlib.crc32(dataset.encode()):08x}" / scene_id / f"{goal}.spec"


def _dims(shape: tuple[int, ...]) -> tuple[int, int, int]:
    """An entry's shape as the header holds it: three dimensions (a RIR's (2, fs) as (2, fs, 1))."""
    if len(shape) > 3:
        raise ValueError(f"entries of shape {shape} do not fit the header")
    return (*shape, *(1,) * (3 - len(shape)))


def _layout(nodes: int, shape: tuple[int, ...]) -> tuple[int, int, int]:
    """(offset of the mask, offset of the data, bytes of one entry)."""
    mask = _HEAD.size
    data = -(-(mask + nodes * 4) // PAGE) * PAGE
    return mask, data, int(np.prod(shape)) * 4


def load(path: Path, nodes: int, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray] | None:
    """(ready mask (nodes, 4), spectrograms (nodes, 4, *shape)) of a stored table, the data a
    private copy-on-write map of the file; None if there is none of this format and shape."""
    try:
        raw = np.memmap(path, dtype=np.uint8, mode="c")
    except (FileNotFoundError, ValueError, OSError):
        return None
    mask_at, data_at, entry = _layout(nodes, shape)
    if raw.size < data_at + nodes * 4 * entry:
        return None
    magic, n, *dims = _HEAD.unpack(raw[: _HEAD.size].tobytes())
    if magic != MAGIC or n != nodes or tuple(dims) != _dims(shape):
        return None
    ready = np.array(raw[mask_at : mask_at + nodes * 4], dtype=bool).reshape(nodes, 4)
    data = raw[data_at : data_at + nodes * 4 * entry].view(np.float32)
    try:
        os.utime(path)  # recently used: the cap deletes the oldest first
    except OSError:
        pass
    return ready, data.reshape(nodes, 4, *shape)


def save(path: Path, ready: np.ndarray, data: np.ndarray) -> None:
    """Write the entries ``ready`` marks (with any the file has gained since it was read) as
    a new file, atomically, then keep the store under its cap."""
    if budget_bytes() == 0:
        return
    nodes, shape = ready.shape[0], data.shape[2:]
    ready = ready.copy()
    other = load(path, nodes, shape)  # another process may have saved entries meanwhile
    mask_at, data_at, entry = _layout(nodes, shape)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    with os.fdopen(fd, "wb") as f:

        def put(source: np.ndarray, pairs: np.ndarray) -> None:
            for node, heading in pairs:
                f.seek(data_at + (int(node) * 4 + int(heading)) * entry)
                f.write(np.ascontiguousarray(source[node, heading]).tobytes())

        try:
            f.truncate(data_at + nodes * 4 * entry)  # entries never written stay holes
            put(data, np.argwhere(ready))
            if other is not None:
                extra = np.argwhere(other[0] & ~ready)
                put(other[1], extra)
                ready[tuple(extra.T)] = True
            f.seek(0)
            f.write(_HEAD.pack(MAGIC, nodes, *_dims(shape)))
            f.seek(mask_at)
            f.write(ready.astype(np.uint8).tobytes())
        except BaseException:
            f.close()
            os.unlink(tmp)
            raise
    os.replace(tmp, path)
    enforce_budget(keep=path)


def disk_bytes() -> tuple[int, list[tuple[float, int, Path]]]:
    """Bytes the store's files take on disk, and (mtime, bytes, path) of each."""
    files = []
    for dirpath, _, names in os.walk(root()):
        for name in names:
            if name.endswith(".spec"):
                p = Path(dirpath) / name
                try:
                    st = p.stat()
                except FileNotFoundError:  # deleted by another process meanwhile
                    continue
                files.append((st.st_mtime, st.st_blocks * 512, p))
    return sum(f[1] for f in files), files


def enforce_budget(keep: Path | None = None, force: bool = False) -> None:
    """Delete the least recently used tables while the store exceeds its cap."""
    global _last_scan
    if not force and time.monotonic() - _last_scan < SCAN_EVERY_S:
        return
    _last_scan = time.monotonic()
    total, files = disk_bytes()
    budget = budget_bytes()
    for _, size, p in sorted(files):
        if total <= budget:
            break
        if p == keep:
            continue
        p.unlink(missing_ok=True)
        total -= size
