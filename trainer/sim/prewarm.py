"""``avnav sim prewarm --spectrograms``: every spectrogram a split can show, computed once, on disk.

Or, where a split plays several sounds at every goal (unheard train: 73), every goal's RIRs
(``prewarm_rirs``): the sound-independent part of its first visits, which every sound played
there reads (audio_tables.py), so a run pays per (goal, sound) only the sound's part.

Training on procedural scenes draws a new goal every episode, so a fresh process computes a
new spectrogram for most steps (~6 ms each on 2 cores). Filling the store ahead of time lets
every later process, resumed run and evaluation read them instead (spectrum_store.py).
Train splits need every (goal, node, heading) of every scene (replica-like heard: 9 scenes,
1,352 nodes, 0.9 M spectrograms, 31 GiB, ~70 min on 2 cores); val and test only the goals of
their fixed episodes.
Tables already complete are skipped, so an interrupted prewarm continues where it stopped.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np

from . import spectrum_store
from .env import AudioGoalCore
from .observations import NodeTable, fill_nodes

CHUNK = 32  # nodes per batch of the simulator's threads


def tables(core: AudioGoalCore) -> list[tuple[str, int, str]]:
    """(scene, goal, sound) of every spectrogram table the core's split can use."""
    if core.fixed_episodes:
        return sorted({(e.scene_id, e.goal, e.sound) for e in core.fixed_episodes})
    return [
        (scene_id, goal, sound)
        for scene_id in core.scene_ids
        for goal in range(core.dataset.scene(scene_id).graph.num_nodes)
        for sound in core.sound_names
    ]


def planned_bytes(core: AudioGoalCore) -> int:
    """What the store takes once every table of the split is complete (float32, every node x
    4 headings of the table's scene)."""
    per_view = 4 * int(np.prod(core.dataset.spectrogram_shape))
    nodes = {s: core.dataset.scene(s).graph.num_nodes for s in core.scene_ids}
    return sum(nodes[scene] * 4 * per_view for scene, _, _ in tables(core))


def goals(core: AudioGoalCore) -> list[tuple[str, int]]:
    """(scene, goal) of every RIR table the core's split can use."""
    return sorted({(scene_id, goal) for scene_id, goal, _ in tables(core)})


def planned_rir_bytes(core: AudioGoalCore) -> int:
    """What the store takes once every RIR table of the split is complete (2 ears x fs
    float32 samples per view: 353 KB at 44.1 kHz, ~10 spectrograms)."""
    nodes = {s: core.dataset.scene(s).graph.num_nodes for s in core.scene_ids}
    return sum(nodes[scene] * 4 * 2 * core.dataset.fs * 4 for scene, _ in goals(core))


def prewarm_rirs(
    core: AudioGoalCore, wrap: Callable[[Iterable], Iterable] = lambda x: x
) -> tuple[int, int, str | None]:
    """Fill and save every goal's RIR table of ``core``'s split, as ``prewarm_spectra`` does
    spectrogram tables; (tables written, already complete, why it stopped early or None)."""
    return _prewarm([lambda g=g: core.goal_rirs(*g, save=True) for g in goals(core)], wrap)


def prewarm_spectra(
    core: AudioGoalCore, wrap: Callable[[Iterable], Iterable] = lambda x: x
) -> tuple[int, int, str | None]:
    """Fill and save every table of ``core``'s split; (tables written, tables already
    complete, why it stopped early or None). ``wrap``: a progress bar around the tables."""
    return _prewarm([lambda t=t: core.audio_table(*t) for t in tables(core)], wrap)


def _prewarm(
    makers: list[Callable[[], NodeTable]], wrap: Callable[[Iterable], Iterable]
) -> tuple[int, int, str | None]:
    """Fill and save the table each of ``makers`` opens, within the store's cap."""
    budget = spectrum_store.budget_bytes()
    if budget == 0:
        return 0, 0, f"${spectrum_store.BUDGET_ENV}=0: the spectrogram store is off"
    used, _ = spectrum_store.disk_bytes()
    written = complete = 0
    for make in wrap(makers):
        table = make()
        if table.ready.all():
            complete += 1
            continue
        size = sum(a.nbytes for a in table.arrays.values())  # the file's size once complete
        if used + size > budget:
            cap = f"${spectrum_store.BUDGET_ENV}={budget / 2**30:.0f} GB"
            return written, complete, f"the store reached its cap ({cap}); raise it for the rest"
        todo = [int(n) for n in np.flatnonzero(~table.ready.all(axis=1))]
        for i in range(0, len(todo), CHUNK):
            fill_nodes(table, todo[i : i + CHUNK])
        table.persist()
        used += size
        written += 1
    return written, complete, None
