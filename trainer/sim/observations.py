"""Observation caches: views per (node, heading), spectrograms per (goal, sound, node, heading).

Observations depend only on those keys (docs/SIMULATOR.md, "Caches"), so each is computed once,
on first use, and then read back by a copy (~0.2 us look-up plus ~10 us to copy 100 KB). Tables are
anonymous memory maps at full size (``anonymous_array``): the operating system only commits
the pages a view actually fills, and the caches count only those bytes against their budget.
Whole tables are evicted least-recently-used when a budget is exceeded; spectrogram tables are
then written to disk (spectrum_store.py) and read back by the next process that needs them.
"""

from __future__ import annotations

import atexit
import mmap
import os
import warnings
import weakref
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import scipy.fft as sfft

from .render import IMAGE_SIZE


def _budget(env_var: str, default_mb: int) -> int:
    return int(float(os.environ.get(env_var, default_mb)) * 2**20)


def file_array(shape: tuple[int, ...], dtype) -> tuple[np.ndarray, int] | None:
    """``anonymous_array``'s memory as an in-memory file (Linux memfd): the same lazily
    committed pages, which the simulator's worker processes can map and fill in place
    (sim_pool.py) instead of sending 353 KB per RIR back through a pipe. (array, its file
    descriptor; the map holds a second), or None where there are no memfds or descriptors
    left."""
    if not hasattr(os, "memfd_create"):
        return None
    dtype = np.dtype(dtype)
    count = int(np.prod(shape))
    size = max(1, count * dtype.itemsize)
    try:
        fd = os.memfd_create("avnav-table", os.MFD_CLOEXEC)
    except OSError:  # out of file descriptors: a plain map, filled by this process
        return None
    try:
        os.ftruncate(fd, size)
        buffer = mmap.mmap(fd, size)
    except OSError:
        os.close(fd)
        return None
    return np.frombuffer(buffer, dtype=dtype, count=count).reshape(shape), fd


def anonymous_array(shape: tuple[int, ...], dtype) -> np.ndarray:
    """An array on its own anonymous memory map: pages become resident only when written and
    go back to the system when the array is dropped. Tables are sparse (an evaluation episode
    fills only the views along its path of a new (goal, sound) table), and np.empty takes
    blocks of up to 32 MB from the heap once glibc's mmap threshold has risen, where they are
    resident in full: caches counting 0.7 GB held 14.8 GB (benchmarks/bench_memory.py)."""
    dtype = np.dtype(dtype)
    count = int(np.prod(shape))
    buffer = mmap.mmap(-1, max(1, count * dtype.itemsize))
    return np.frombuffer(buffer, dtype=dtype, count=count).reshape(shape)


class NodeTable:
    """Per-view arrays of shape (num_nodes, 4 headings, ...), filled on first use.

    ``compute(nodes, headings)`` returns the arrays for those (node, heading) pairs; None
    for a subclass that overrides ``compute_many``.
    """

    def __init__(
        self,
        num_nodes: int,
        shapes: dict[str, tuple[tuple[int, ...], np.dtype]],
        compute: Callable[[np.ndarray, np.ndarray], dict[str, np.ndarray]] | None,
        stored: tuple[np.ndarray, dict[str, np.ndarray]] | None = None,
        save: Callable[[NodeTable], None] | None = None,
        in_files: bool = False,
    ):
        """``stored``: (ready mask, arrays) read from disk (copy-on-write maps, written only
        where this process fills more); ``save`` writes the table back (``persist``);
        ``in_files``: arrays in in-memory files that worker processes fill in place
        (``location``)."""
        self._files: dict[str, tuple[int, int]] = {}  # key -> (file descriptor, inode)
        if stored is None:
            self.arrays = {}
            for k, (shape, dt) in shapes.items():
                made = file_array((num_nodes, 4, *shape), dt) if in_files else None
                if made is None:
                    self.arrays[k] = anonymous_array((num_nodes, 4, *shape), dt)
                else:
                    self.arrays[k], fd = made
                    self._files[k] = fd, os.fstat(fd).st_ino
            if self._files:  # closed with the table (its map keeps the memory until then)
                weakref.finalize(self, _close, [fd for fd, _ in self._files.values()])
            self.ready = np.zeros((num_nodes, 4), dtype=bool)
        else:
            self.ready, self.arrays = stored
        self.filled = int(self.ready.sum())  # kept by hand: budgets are checked after fills
        self.saved = self.filled  # entries already on disk (0 for a table made here)
        self._compute = compute
        self._save = save
        self._view_bytes = sum(a[0, 0].nbytes for a in self.arrays.values())

    @property
    def nbytes(self) -> int:
        """Bytes of this process's own memory: entries read from disk live in the page cache,
        which the system reclaims, so they do not count against a budget."""
        return (self.filled - self.saved) * self._view_bytes

    def persist(self) -> None:
        """Write the table to disk if it has entries the disk lacks (tables with a ``save``)."""
        if self._save is not None and self.filled > self.saved:
            self._save(self)
            self.saved = self.filled

    def ensure(self, node: int, heading: int) -> bool:
        """Compute one view if it is not filled yet; True if it was computed."""
        return compute_missing([(self, node, heading)])

    def compute(self, node: int, heading: int) -> dict[str, np.ndarray]:
        """One view's arrays, not stored (safe to call from several threads)."""
        return self.compute_many(np.array([node]), np.array([heading]))

    def compute_many(self, nodes: np.ndarray, headings: np.ndarray) -> dict[str, np.ndarray]:
        """The arrays of views (nodes[k], headings[k]), not stored (thread-safe)."""
        return self._compute(nodes, headings)

    @classmethod
    def compute_jobs(cls, jobs: list[tuple[NodeTable, int, int]]) -> list[dict[str, np.ndarray]]:
        """The arrays of (table, node, heading) jobs of this kind of table, one job per
        thread of the simulator; kinds whose entries batch better override it."""
        return in_parallel(lambda j: j[0].compute(j[1], j[2]), jobs)

    def location(self, key: str, node: int, heading: int) -> tuple | None:
        """Where a worker process writes entry (node, heading) of array ``key`` in place:
        (this process's id, file descriptor, inode, byte offset, dtype, shape of an entry);
        None for arrays that are not in files (read from disk, or no memfds)."""
        if key not in self._files:
            return None
        a = self.arrays[key]
        entry = a[0, 0].nbytes
        fd, inode = self._files[key]
        return os.getpid(), fd, inode, (node * 4 + heading) * entry, a.dtype.str, a.shape[2:]

    def store(self, node: int, heading: int, values: dict[str, np.ndarray] | None) -> None:
        """Keep entry (node, heading); ``values`` None: a worker wrote it in place."""
        if self.ready[node, heading]:
            return
        for k, a in self.arrays.items():
            if values is not None:
                a[node, heading] = values[k][0]
        self.ready[node, heading] = True
        self.filled += 1

    def fill_all(self, values: dict[str, np.ndarray]) -> None:
        for k, a in self.arrays.items():
            a[:] = values[k]
        self.ready[:] = True
        self.filled = self.ready.size


def _close(fds: list[int]) -> None:
    for fd in fds:
        os.close(fd)


class LRUTables:
    """NodeTables by key, evicting the least recently used when their bytes exceed a budget."""

    def __init__(self, budget_bytes: int):
        self.budget = budget_bytes
        self._tables: OrderedDict = OrderedDict()

    def get(self, key, make: Callable[[], NodeTable]) -> NodeTable:
        table = self._tables.get(key)
        if table is None:
            table = self._tables[key] = make()
        self._tables.move_to_end(key)
        return table

    def trim(self) -> None:
        """Drop old tables until within budget (the newest one always stays), writing those
        kept on disk back first."""
        total = sum(t.nbytes for t in self._tables.values())
        while total > self.budget and len(self._tables) > 1:
            _, old = self._tables.popitem(last=False)
            total -= old.nbytes
            _persist(old)

    def persist_all(self) -> None:
        for table in list(self._tables.values()):
            _persist(table)

    @property
    def nbytes(self) -> int:
        return sum(t.nbytes for t in self._tables.values())


_unsaved_warned = False


def _persist(table: NodeTable) -> None:
    """Write a table back; a full or read-only disk costs the speed-up, never the run."""
    global _unsaved_warned
    try:
        table.persist()
    except OSError as exc:
        if not _unsaved_warned:
            warnings.warn(f"spectrogram tables are not saved to disk: {exc}", stacklevel=2)
            _unsaved_warned = True


def view_shapes(depth: bool, rgb: bool) -> dict:
    shapes = {}
    if depth:
        shapes["depth"] = ((IMAGE_SIZE, IMAGE_SIZE, 1), np.dtype(np.float32))
    if rgb:
        shapes["rgb"] = ((IMAGE_SIZE, IMAGE_SIZE, 3), np.dtype(np.uint8))
    return shapes


VIEW_BUDGET_ENV = "AVNAV_VIEW_CACHE_MB"
AUDIO_BUDGET_ENV = "AVNAV_AUDIO_CACHE_MB"
RIR_BUDGET_ENV = "AVNAV_RIR_CACHE_MB"  # the goals' RIR tables (audio_tables.py)


_SHARED: dict[str, LRUTables] = {}


def shared_cache(kind: str) -> LRUTables:
    """The process-wide cache of views, spectrograms or RIRs, shared by every env in the process.

    Budgets (MiB) come from $AVNAV_VIEW_CACHE_MB (default 4096), $AVNAV_AUDIO_CACHE_MB (2048)
    and $AVNAV_RIR_CACHE_MB (1024: ~3,000 binaural RIRs at 44.1 kHz, 353 KB each; 0 = off).
    """
    if kind not in _SHARED:
        env_var, default = {
            "views": (VIEW_BUDGET_ENV, 4096),
            "audio": (AUDIO_BUDGET_ENV, 2048),
            "rirs": (RIR_BUDGET_ENV, 1024),
        }[kind]
        _SHARED[kind] = LRUTables(_budget(env_var, default))
        atexit.register(_SHARED[kind].persist_all)  # what a process filled outlives it
    return _SHARED[kind]


SIM_THREADS_ENV = "AVNAV_SIM_THREADS"
_POOL: tuple[int, ThreadPoolExecutor] | None = None  # (threads, pool)


def sim_threads() -> int:
    """Cores computing missing observations: $AVNAV_SIM_THREADS; else a worker's share of the
    cores for each run ($AVNAV_TORCH_THREADS, set by ``avnav worker``); else every usable core.

    Spectrograms a step sees for the first time are computed by as many worker processes
    (sim_pool.py: a RIR holds the GIL, so threads barely scale it), views and the rest on as
    many threads (much of them, FFTs and renders, runs outside the GIL; the network is idle
    while the envs step).
    """
    value = os.environ.get(SIM_THREADS_ENV, "")
    if value:
        if not value.isdigit() or int(value) < 1:
            raise ValueError(f"${SIM_THREADS_ENV}={value!r} must be a positive integer")
        return int(value)
    share = os.environ.get("AVNAV_TORCH_THREADS", "")
    return int(share) if share.isdigit() and int(share) > 0 else len(os.sched_getaffinity(0))


def compute_missing(jobs: list[tuple[NodeTable, int, int]]) -> bool:
    """Compute and store the (table, node, heading) views not filled yet; True if any was.

    With several jobs and threads they run in parallel, each kind of table computing its jobs
    together (``NodeTable.compute_jobs``); tables are written by this thread.
    """
    jobs = [j for j in dict.fromkeys(jobs) if not j[0].ready[j[1], j[2]]]
    if not jobs:
        return False
    kinds: dict[type, list] = {}
    for job in jobs:
        kinds.setdefault(type(job[0]), []).append(job)
    for kind, group in kinds.items():
        for (table, node, heading), values in zip(group, kind.compute_jobs(group), strict=True):
            table.store(node, heading, values)
    return True


def fill_nodes(table: NodeTable, nodes: list[int]) -> None:
    """Compute and store all four headings of each of ``nodes``, one job per node (the
    headings share a RIR's paths and tail), in parallel: how prewarming fills whole tables."""
    headings = np.arange(4)
    results = in_parallel(lambda n: table.compute_many(np.full(4, n), headings), nodes)
    for node, values in zip(nodes, results, strict=True):
        for h in headings:
            table.store(node, int(h), {k: v[h : h + 1] for k, v in values.items()})


def in_parallel(fn: Callable, items: list) -> list:
    """``[fn(x) for x in items]`` on the simulator's threads (sim_threads)."""
    global _POOL
    threads = sim_threads()
    if len(items) == 1 or threads == 1:
        return [fn(x) for x in items]
    if _POOL is None or _POOL[0] != threads:
        _POOL = threads, ThreadPoolExecutor(threads, thread_name_prefix="avnav-sim")
    return list(_POOL[1].map(fn, items))


def binaural_audio(clip_spectrum: np.ndarray, rirs: np.ndarray, fs: int) -> np.ndarray:
    """``fftconvolve(clip, rir)[:fs]`` for every RIR (..., 2, L) as SoundSpaces: (..., 2, fs).

    ``clip_spectrum`` is ``rfft(clip, n)`` with ``n = audio_fft_size(fs)``, cached per sound.
    """
    n = audio_fft_size(fs)
    # The clip is real, so the two ears convolve as one complex signal left + i right: one
    # complex FFT each way instead of a real one per ear (pocketfft's real transforms are the
    # slower), in single precision (2e-7 of the peak from double precision).
    half = clip_spectrum.astype(np.complex64, copy=False)
    clip = np.concatenate([half, np.conj(half[1 : n - len(half) + 1][::-1])])  # all n bins
    ears = rirs[..., 0, :fs].astype(np.complex64)
    ears.imag = rirs[..., 1, :fs]
    both = sfft.ifft(sfft.fft(ears, n, axis=-1) * clip, axis=-1)[..., :fs]
    return np.stack([both.real, both.imag], axis=-2)


def audio_fft_size(fs: int) -> int:
    """FFT length for a linear convolution of a 1 s clip with a 1 s RIR."""
    return sfft.next_fast_len(2 * fs - 1, real=True)
