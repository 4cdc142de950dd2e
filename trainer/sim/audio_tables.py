"""Spectrogram tables filled from their goal's RIR table: a first visit split at the sound.

A first visit of (goal, sound, node, heading) is a binaural RIR (paths, reflections, the
directional tail, the head model) and then the sound's part (the convolution with the clip and
the STFT). The RIR does not depend on the sound, so it is kept per (scene, goal) in a RIR table
of its own ($AVNAV_RIR_CACHE_MB, least recently used first, as the other caches) and every sound
played at that goal reads it there: an unheard run (73 training sounds at every goal) pays the
RIR once per (goal, node, heading) while it stays in memory, and per (goal, sound) only the
sound's part, which runs batched (batched_audio.py) over all the spectrograms a step needs.
Either way the spectrograms are the numbers the per-observation path gives
(tests/test_batched_audio.py).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from . import sim_pool
from .batched_audio import audio_device, spectrograms, spectrograms_in_parallel
from .observations import NodeTable, in_parallel, sim_threads


def rir_table(
    num_nodes: int,
    fs: int,
    compute_rirs: Callable,
    stored: tuple[np.ndarray, np.ndarray] | None = None,
    save: Callable[[NodeTable], None] | None = None,
    in_files: bool = False,
) -> NodeTable:
    """The binaural RIRs (2 ears, fs samples) from one goal to every (node, heading), filled on
    first use; ``compute_rirs(nodes, headings)`` gives (K, 2, fs) float32. ``stored``: (ready
    mask, RIRs) read from disk (spectrum_store.py), ``save`` writes the table back;
    ``in_files``: in in-memory files, which the simulator's worker processes fill in place
    (instead of sending 353 KB a RIR back through a pipe to be copied and page-faulted into
    the table by this process)."""
    return NodeTable(
        num_nodes,
        {"rir": ((2, fs), np.dtype(np.float32))},
        lambda nodes, headings: {"rir": compute_rirs(nodes, headings)},
        None if stored is None else (stored[0], {"rir": stored[1]}),
        save,
        in_files=in_files,
    )


class SpectrogramTable(NodeTable):
    """The spectrograms of one sound at one goal, from (node, heading), filled on first use.

    ``compute_rirs(nodes, headings)`` gives the goal's RIRs (K, 2, fs). ``rirs()``, if given,
    the goal's RIR table, where they are kept for every sound played there: looked up in its
    cache at each use rather than held, so a table evicted there is freed even while
    spectrogram tables of its goal live on. Without it each RIR is computed for its use only.
    ``clip``: the sound's full spectrum (batched_audio.full_spectrum). ``source``: (the env's
    dataset arguments, scene_id, goal, sound), from which the simulator's worker processes
    compute the same entries (sim_pool.py); without it every entry is computed here.
    """

    def __init__(
        self,
        num_nodes: int,
        shape: tuple[int, ...],
        clip: np.ndarray,
        fs: int,
        compute_rirs: Callable[[np.ndarray, np.ndarray], np.ndarray],
        rirs: Callable[[], NodeTable] | None = None,
        stored: tuple[np.ndarray, dict[str, np.ndarray]] | None = None,
        save: Callable[[NodeTable], None] | None = None,
        source: tuple | None = None,
    ):
        # No compute function: ``compute_many`` is overridden. (Passing the bound method
        # would make a reference cycle, and evicted tables would keep their memory until the
        # cyclic garbage collector ran: resident memory 1.5 GB -> 2.3 GB and growing over
        # 6,000 steps of bench_memory.py's train-unheard, caches counting 0.5 GB.)
        super().__init__(
            num_nodes, {"spectrogram": (shape, np.dtype(np.float32))}, None, stored, save
        )
        self.clip, self.fs, self.compute_rirs, self.rirs = clip, fs, compute_rirs, rirs
        self.source = source

    def compute_many(self, nodes: np.ndarray, headings: np.ndarray) -> dict[str, np.ndarray]:
        """Entries computed without storing anything (thread-safe): how prewarming fills
        whole tables. RIRs already in the goal's table are read, the others computed."""
        if self.rirs is None:
            rirs = self.compute_rirs(nodes, headings)
        else:
            table = self.rirs()
            rirs = np.empty((len(nodes), *table.arrays["rir"].shape[2:]), dtype=np.float32)
            held = table.ready[nodes, headings]
            rirs[held] = table.arrays["rir"][nodes[held], headings[held]]
            if (~held).any():
                rirs[~held] = self.compute_rirs(nodes[~held], headings[~held])
        return {"spectrogram": spectrograms(rirs, [self.clip] * len(nodes), self.fs)}

    @classmethod
    def compute_jobs(cls, jobs: list[tuple[NodeTable, int, int]]) -> list[dict[str, np.ndarray]]:
        """The spectrograms of (table, node, heading) jobs. Those whose RIR is not held go to
        the simulator's worker processes as whole first visits (sim_pool.py) where there are
        some; the rest, and all of them without workers, are computed here: the RIRs they lack
        in parallel on threads (stored in their goal's table by this thread where one keeps
        them), then the sound's part of all of them as one batch across the threads."""
        goal_tables = {}  # one look-up of each goal's RIR table per spectrogram table and call
        for table, _, _ in jobs:
            if id(table) not in goal_tables:
                goal_tables[id(table)] = table.rirs() if table.rirs is not None else None
        kept = [goal_tables[id(t)] for t, _, _ in jobs]
        shares, futures = _send(jobs, kept)
        sent = {i for share in shares for rows in share for i in rows}
        out = _compute_here(jobs, kept, [i for i in range(len(jobs)) if i not in sent])
        results = sim_pool.gather(futures) if futures else None
        if results is None:  # no workers, or one died: this process computes their share
            out.update(_compute_here(jobs, kept, sorted(sent)))
            return [out[i] for i in range(len(jobs))]
        on_device = audio_device() is not None  # the workers sent RIRs only (a GPU hears)
        known = {}
        for share, result in zip(shares, results, strict=True):
            for rows, (rir, spectra) in zip(share, result, strict=True):
                _, node, heading = jobs[rows[0]]
                if kept[rows[0]] is not None:  # rir None: the worker wrote it in place
                    kept[rows[0]].store(node, heading, rir if rir is None else {"rir": rir[None]})
                elif on_device:
                    known.update((i, rir[None]) for i in rows)
                for i, spectrogram in zip(rows, spectra, strict=not on_device):
                    out[i] = {"spectrogram": spectrogram[None]}
        if on_device:  # the sound's part of all of them here, as one batch on the device
            out.update(_compute_here(jobs, kept, sorted(sent), known))
        return [out[i] for i in range(len(jobs))]


SHARES_PER_WORKER = 4


def _send(jobs: list, kept: list) -> tuple[list, list | None]:
    """Give the first visits whose RIR is not held to the worker processes, in
    ``SHARES_PER_WORKER`` shares per worker: ([the rows of each request of a share, ...] per
    share, their futures), or ([], None) where the workers are not used (one core, fewer than
    two RIRs to compute).
    A request is one (goal, node, heading): its RIR computed once for every sound the jobs
    play there."""
    workers = sim_threads()
    if workers < 2:
        return [], None
    requests: dict[tuple, list[int]] = {}
    for i, ((table, node, heading), goal_table) in enumerate(zip(jobs, kept, strict=True)):
        if table.source is None or (goal_table is not None and goal_table.ready[node, heading]):
            continue
        spec, scene_id, goal, _ = table.source
        requests.setdefault((spec, scene_id, goal, node, heading), []).append(i)
    if len(requests) < 2:
        return [], None
    shares, args = [], []
    for spec in dict.fromkeys(key[0] for key in requests):  # one dataset per env
        keys = [key for key in requests if key[0] == spec]
        # SHARES_PER_WORKER shares a worker: first visits differ in cost (scenes, paths), and
        # with one share each the slower finished 20-30 % after the faster; on 2 cores 1, 2, 4
        # and 8 shares alternated in one process had no consistent winner over three
        # invocations (`bench_sim.py --parts shares`, docs/BENCHMARKS.md), so four stay.
        count = min(len(keys), workers * SHARES_PER_WORKER)
        for part in np.array_split(np.arange(len(keys)), count):
            share = [requests[keys[j]] for j in part]
            shares.append(share)
            share_requests = [
                _request(keys[j], rows, jobs, kept) for j, rows in zip(part, share, strict=True)
            ]
            args.append((spec, share_requests))
    futures = sim_pool.submit(workers, sim_pool.first_visits, args)
    if futures is None:
        return [], None
    return shares, futures


def _request(key: tuple, rows: list[int], jobs: list, kept: list) -> tuple:
    """A worker's request for the jobs ``rows`` at one (goal, node, heading): the sounds they
    play there and where the RIR goes (in place into the goal's table, back here, or nowhere
    when the goal keeps none); the spectrograms (36 KB) always come back here."""
    _, scene_id, goal, node, heading = key
    goal_table = kept[rows[0]]
    rir_to = None if goal_table is None else goal_table.location("rir", node, heading) or "return"
    if audio_device() is not None:  # the RIR only, always to this process (its GPU hears it)
        return scene_id, goal, node, heading, (), rir_to or "return"
    sounds = tuple(jobs[i][0].source[3] for i in rows)
    return scene_id, goal, node, heading, sounds, rir_to


def _compute_here(
    jobs: list, kept: list, rows: list[int], known: dict | None = None
) -> dict[int, dict[str, np.ndarray]]:
    """The spectrograms of jobs ``rows`` in this process: the RIRs they lack on the simulator's
    threads (``known``: row -> RIR (1, 2, L) computed already, of a goal keeping none), then
    the sound's part as one batch across them (or on the GPU, batched_audio.use_device)."""
    known = known or {}
    if not rows:
        return {}
    missing = [
        j
        for j in dict.fromkeys(
            (kept[i], jobs[i][1], jobs[i][2]) for i in rows if kept[i] is not None
        )
        if not j[0].ready[j[1], j[2]]
    ]
    alone = [i for i in rows if kept[i] is None and i not in known]
    fetch = [(lambda ns, hs, t=t: t.compute_many(ns, hs)["rir"], n, h) for t, n, h in missing]
    fetch += [(jobs[i][0].compute_rirs, jobs[i][1], jobs[i][2]) for i in alone]
    computed = in_parallel(lambda f: f[0](np.array([f[1]]), np.array([f[2]])), fetch)
    for (table, node, heading), rir in zip(missing, computed[: len(missing)], strict=True):
        table.store(node, heading, {"rir": rir})
    own = {**known, **dict(zip(alone, computed[len(missing) :], strict=True))}
    out = {}
    for fs in {jobs[i][0].fs for i in rows}:  # one rate per env; envs may share a step's call
        same = [i for i in rows if jobs[i][0].fs == fs]
        rirs = np.stack(
            [own[i][0] if i in own else kept[i].arrays["rir"][jobs[i][1], jobs[i][2]] for i in same]
        )
        clips = [jobs[i][0].clip for i in same]
        batch = spectrograms_in_parallel(rirs, clips, fs, in_parallel, sim_threads())
        for i, spectrogram in zip(same, batch, strict=True):
            out[i] = {"spectrogram": spectrogram[None]}
    return out
