"""First visits in worker processes: the simulator on every core a run is given.

A first visit is a binaural RIR (paths, reflections, the directional tail, the head model:
mostly small numpy operations that hold the GIL) and then the sound's part (large FFTs, which
release it). On threads the RIR does not scale past the GIL. Here the missing spectrograms of a
vector step go to worker processes (``AVNAV_SIM_PROCESSES``), each of which computes whole
first visits: the RIR once per (goal, node, heading), then the spectrogram of every sound the
step asks for there.

The workers are forked when a process makes its first env of several agents (Linux; elsewhere
spawned; one agent asks for one observation at a time and starts none). A worker builds the
scenes it meets from the env's arguments (``resolve_dataset``), so its numbers are those of
the process itself (tests/test_sim_pool.py).
They write the RIRs a run keeps straight into its tables (in-memory files,
observations.file_array) and send back the spectrograms. Workers exit when the process that
started them is gone (a watchdog thread), and a worker that dies (out of memory) makes this
process compute its first visits itself, with one warning, instead of failing the run.
"""

from __future__ import annotations

import math
import mmap
import multiprocessing
import os
import signal
import sys
import threading
import time
import warnings
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

import numpy as np

PROCESSES_ENV = "AVNAV_SIM_PROCESSES"

# ((workers, pid of the process that made it, its $AVNAV_* variables), pool): a forked child
# must not use its parent's, and workers read the caches and stores of the variables they
# were started with.
_POOL: tuple[tuple, ProcessPoolExecutor] | None = None
_BROKEN = False  # a worker died: this process computes its first visits itself from then on
_IN_WORKER = False


# With "auto", processes from this many cores. On 2 cores processes gave a step's first visits
# 1.5-1.7x one core and threads 1.1-1.4x, but training end to end alike (~300 frames/s), and each
# worker holds its own scenes and acoustic models (~0.7 GB on replica-like), so threads are
# the default there; with more cores the GIL, which a RIR holds, caps threads
# (docs/BENCHMARKS.md, "First visits across cores").
AUTO_FROM_CORES = 4


def processes_setting() -> str:
    """$AVNAV_SIM_PROCESSES: ``auto`` (default: worker processes from AUTO_FROM_CORES cores
    on), ``1`` (from two cores on) or ``0`` (threads of this process only)."""
    value = os.environ.get(PROCESSES_ENV, "auto")
    if value not in ("auto", "0", "1"):
        raise ValueError(f"${PROCESSES_ENV}={value!r} must be auto, 0 or 1")
    return value


def wanted(workers: int) -> bool:
    """Whether first visits go to worker processes: enough cores for $AVNAV_SIM_PROCESSES,
    not inside a worker, no worker died."""
    setting = processes_setting()
    least = {"auto": AUTO_FROM_CORES, "1": 2, "0": math.inf}[setting]
    return workers >= least and not _IN_WORKER and not _BROKEN


def pool(workers: int) -> ProcessPoolExecutor | None:
    """The process-wide pool of ``workers`` simulator processes, started on first use; None
    where first visits stay in this process (one core, $AVNAV_SIM_PROCESSES=0, inside a
    worker, after a worker died)."""
    global _POOL
    if not wanted(workers):
        return None
    settings = {k: v for k, v in os.environ.items() if k.startswith("AVNAV_")}
    for own in ("AVNAV_SIM_THREADS", PROCESSES_ENV):  # the workers' own are theirs to set
        settings.pop(own, None)
    key = (workers, os.getpid(), tuple(sorted(settings.items())))
    if _POOL is not None and _POOL[0] != key:
        if _POOL[0][1] == os.getpid():
            _POOL[1].shutdown(wait=False, cancel_futures=True)
        _POOL = None
    if _POOL is None:
        _more_file_descriptors()
        # Forked, not spawned or forked from a fork server: those import the script that made
        # the env again in every worker (scripts without an ``if __name__ == "__main__"``
        # guard would run twice, or fail), and they start in seconds instead of milliseconds.
        method = "fork" if sys.platform.startswith("linux") else "spawn"
        executor = ProcessPoolExecutor(
            workers,
            mp_context=multiprocessing.get_context(method),
            initializer=_start_worker,
            initargs=(settings,),
        )
        # All of them now (a forked pool starts all at its first job anyway), while the
        # caller holds no table yet: a fork shares the maps of those that exist, and the
        # workers would keep their memory for as long as they live.
        executor.submit(int).result()
        _POOL = key, executor
    return _POOL[1]


def _more_file_descriptors() -> None:
    """Raise the soft limit on open files towards the hard one: each RIR table the workers
    fill in place holds two descriptors (observations.file_array), and a run holds up to
    ~3,000 tables within the default budget; 1,024 is a common soft limit. Past the limit,
    tables fall back to plain maps (slower, never wrong)."""
    try:
        import resource
    except ImportError:  # not on this platform
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    want = 65536 if hard == resource.RLIM_INFINITY else min(hard, 65536)
    if soft != resource.RLIM_INFINITY and soft < want:
        resource.setrlimit(resource.RLIMIT_NOFILE, (want, hard))


def submit(workers: int, fn, shares: list) -> list[Future] | None:
    """Start ``fn(*share)`` for each share on the pool's processes; None where there is no
    pool (``pool``): the caller computes them itself."""
    executor = pool(workers)
    if executor is None:
        return None
    try:
        return [executor.submit(fn, *share) for share in shares]
    except BrokenProcessPool:
        _broke()
        return None


def gather(futures: list[Future]) -> list | None:
    """The results of ``submit``'s futures, in order; None if the pool broke (a worker was
    killed) before they were all in, in which case the caller computes them itself. Other
    errors (a missing SoundSpaces RIR file, say) are raised here as the worker raised them."""
    try:
        return [f.result() for f in futures]
    except BrokenProcessPool:
        _broke()
        return None


def _broke() -> None:
    global _BROKEN
    _BROKEN = True
    warnings.warn(
        "a simulator worker process died (out of memory?): first visits are computed in the "
        "training process from now on",
        stacklevel=3,
    )


def shutdown() -> None:
    """Stop this process's workers (tests; the workers also stop when this process ends)."""
    global _POOL, _BROKEN
    if _POOL is not None and _POOL[0][1] == os.getpid():
        _POOL[1].shutdown(wait=True, cancel_futures=True)
    _POOL, _BROKEN = None, False


def _start_worker(settings: dict) -> None:
    """In a new worker: the run's $AVNAV_* settings (a spawned worker may not inherit them),
    one thread of everything (the pool is the parallelism), a stop left to the
    run (it ends its workers), and a watchdog that ends the worker when the process that
    started it is gone, even by SIGKILL."""
    global _IN_WORKER, _POOL
    _IN_WORKER, _POOL = True, None
    from .batched_audio import use_device

    use_device(None)  # a worker hears on the CPU: a forked CUDA context is unusable
    for k in [k for k in os.environ if k.startswith("AVNAV_")]:
        del os.environ[k]
    os.environ.update(settings, AVNAV_SIM_THREADS="1")
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(0)

    threading.Thread(target=watch, name="avnav-sim-watchdog", daemon=True).start()


# ---- in the workers ------------------------------------------------------------------------

_CLIPS: dict[tuple, np.ndarray] = {}


def first_visits(spec: tuple, requests: list[tuple]) -> list[tuple]:
    """Whole first visits in a worker. ``spec``: the env's (dataset, sound_folder,
    allow_pickle); each request (scene_id, goal, node, heading, sounds, rir_to): the RIR once,
    then the spectrogram of each sound (none: the RIR only). ``rir_to`` is where the RIR goes
    (a table's ``location``, "return", or None: not kept). Returns per request (the RIR, or
    None where it was written in place or is not kept; the spectrograms (len(sounds), F, T,
    2))."""
    from .batched_audio import spectrograms
    from .resolve import resolve_dataset

    ds = resolve_dataset(*spec)
    rirs = [ds.rirs_at(s, g, np.array([n]), np.array([h]))[0] for s, g, n, h, *_ in requests]
    rows = [k for k, (*_, sounds, _) in enumerate(requests) for _ in sounds]
    clips = [_clip(spec, ds, sound) for *_, sounds, _ in requests for sound in sounds]
    # No sounds: the RIRs only (the run computes the sound's part on its GPU).
    batch = spectrograms(np.stack([rirs[k] for k in rows]), clips, ds.fs) if rows else []
    out, start = [], 0
    with _Files() as files:
        for k, (*_, sounds, rir_to) in enumerate(requests):
            out.append((files.put(rir_to, rirs[k]), batch[start : start + len(sounds)]))
            start += len(sounds)
    return out


def _clip(spec: tuple, ds, sound: str) -> np.ndarray:
    """A sound's full spectrum (batched_audio.full_spectrum), made once per worker."""
    from .batched_audio import full_spectrum
    from .observations import audio_fft_size

    if (spec, sound) not in _CLIPS:
        n_fft = audio_fft_size(ds.fs)
        _CLIPS[spec, sound] = full_spectrum(ds.sounds.spectrum(sound, n_fft), n_fft)
    return _CLIPS[spec, sound]


def prepare(spec: tuple, scene_ids: list[str], sounds: list[str], hold_s: float) -> int:
    """Build the scenes' acoustic models and the sounds' spectra in a worker, then hold it
    for ``hold_s`` (so that each of several such tasks lands on its own worker): what a run's
    first minutes do, for a benchmark that times workers in their steady state. Returns the
    worker's process id."""
    from .resolve import resolve_dataset

    ds = resolve_dataset(*spec)
    for scene_id in scene_ids:
        ds.acoustics(scene_id)
    for sound in sounds:
        _clip(spec, ds, sound)
    time.sleep(hold_s)
    return os.getpid()


class _Files:
    """The parent's table files a share writes into, each mapped once for the share and
    unmapped after it (a map held longer would keep an evicted table's memory alive)."""

    def __init__(self):
        self._maps: dict[tuple, mmap.mmap] = {}

    def put(self, to, value: np.ndarray) -> np.ndarray | None:
        """Write ``value`` at ``to`` (a ``NodeTable.location``); returns what the parent
        stores itself: ``value`` for "return" or a table without a file, None otherwise."""
        if to is None:
            return None
        if to == "return":
            return value
        pid, fd, inode, offset, dtype, shape = to
        target = self._map(pid, fd, inode)
        if target is None:
            return value
        dest = np.frombuffer(target, dtype=dtype, count=int(np.prod(shape)), offset=offset)
        dest[:] = value.reshape(-1)
        del dest
        return None

    def _map(self, pid: int, fd: int, inode: int) -> mmap.mmap | None:
        if (pid, fd, inode) not in self._maps:
            try:
                with open(f"/proc/{pid}/fd/{fd}", "r+b") as f:
                    if os.fstat(f.fileno()).st_ino != inode:  # not the table's file any more
                        return None
                    self._maps[pid, fd, inode] = mmap.mmap(f.fileno(), 0)
            except OSError:
                return None
        return self._maps[pid, fd, inode]

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for m in self._maps.values():
            m.close()
