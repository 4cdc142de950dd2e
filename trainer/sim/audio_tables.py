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

from .batched_audio import spectrograms, spectrograms_in_parallel
from .observations import NodeTable, in_parallel, sim_threads


def rir_table(
    num_nodes: int,
    fs: int,
    compute_rirs: Callable,
    stored: tuple[np.ndarray, np.ndarray] | None = None,
    save: Callable[[NodeTable], None] | None = None,
) -> NodeTable:
    """The binaural RIRs (2 ears, fs samples) from one goal to every (node, heading), filled on
    first use; ``compute_rirs(nodes, headings)`` gives (K, 2, fs) float32. ``stored``: (ready
    mask, RIRs) read from disk (spectrum_store.py), ``save`` writes the table back."""
    return NodeTable(
        num_nodes,
        {"rir": ((2, fs), np.dtype(np.float32))},
        lambda nodes, headings: {"rir": compute_rirs(nodes, headings)},
        None if stored is None else (stored[0], {"rir": stored[1]}),
        save,
    )


class SpectrogramTable(NodeTable):
    """The spectrograms of one sound at one goal, from (node, heading), filled on first use.

    ``compute_rirs(nodes, headings)`` gives the goal's RIRs (K, 2, fs). ``rirs()``, if given,
    the goal's RIR table, where they are kept for every sound played there: looked up in its
    cache at each use rather than held, so a table evicted there is freed even while
    spectrogram tables of its goal live on. Without it each RIR is computed for its use only.
    ``clip``: the sound's full spectrum (batched_audio.full_spectrum).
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
    ):
        # No compute function: ``compute_many`` is overridden. (Passing the bound method
        # would make a reference cycle, and evicted tables would keep their memory until the
        # cyclic garbage collector ran: resident memory 1.5 GB -> 2.3 GB and growing over
        # 6,000 steps of bench_memory.py's train-unheard, caches counting 0.5 GB.)
        super().__init__(
            num_nodes, {"spectrogram": (shape, np.dtype(np.float32))}, None, stored, save
        )
        self.clip, self.fs, self.compute_rirs, self.rirs = clip, fs, compute_rirs, rirs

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
        """The spectrograms of (table, node, heading) jobs: the RIRs they lack computed in
        parallel (stored in their goal's table by this thread where one keeps them), then the
        sound's part of all of them as one batch across the simulator's threads."""
        goal_tables = {}  # one look-up of each goal's RIR table per spectrogram table and call
        for table, _, _ in jobs:
            if id(table) not in goal_tables:
                goal_tables[id(table)] = table.rirs() if table.rirs is not None else None
        kept = [(goal_tables[id(t)], n, h) for t, n, h in jobs]
        missing = [
            j
            for j in dict.fromkeys(k for k in kept if k[0] is not None)
            if not j[0].ready[j[1], j[2]]
        ]
        alone = [i for i, k in enumerate(kept) if k[0] is None]
        fetch = [(lambda ns, hs, t=t: t.compute_many(ns, hs)["rir"], n, h) for t, n, h in missing]
        fetch += [(jobs[i][0].compute_rirs, jobs[i][1], jobs[i][2]) for i in alone]
        computed = in_parallel(lambda f: f[0](np.array([f[1]]), np.array([f[2]])), fetch)
        for (table, node, heading), rir in zip(missing, computed[: len(missing)], strict=True):
            table.store(node, heading, {"rir": rir})
        own = dict(zip(alone, computed[len(missing) :], strict=True))
        out: list = [None] * len(jobs)
        for fs in {t.fs for t, _, _ in jobs}:  # one rate per env; envs may share a step's call
            rows = [i for i, (t, _, _) in enumerate(jobs) if t.fs == fs]
            rirs = np.stack(
                [
                    own[i][0] if i in own else kept[i][0].arrays["rir"][kept[i][1], kept[i][2]]
                    for i in rows
                ]
            )
            clips = [jobs[i][0].clip for i in rows]
            batch = spectrograms_in_parallel(rirs, clips, fs, in_parallel, sim_threads())
            for i, spectrogram in zip(rows, batch, strict=True):
                out[i] = {"spectrogram": spectrogram[None]}
        return out
