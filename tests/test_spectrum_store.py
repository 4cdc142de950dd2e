"""Spectrogram tables on disk: bit-identical reads, no recomputation, merges, the cap, bad files."""

import numpy as np
import pytest

from trainer.sim import observations, spectrum_store
from trainer.sim.datasets import ProceduralDataset
from trainer.sim.env import AudioGoalVectorEnv

SHAPE = (32, 32, 2)  # 8 KiB per entry: holes show at the file system's 4 KiB blocks


@pytest.fixture
def store(tmp_path, monkeypatch):
    monkeypatch.setenv("AVNAV_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(spectrum_store, "_last_scan", 0.0)
    monkeypatch.setattr(observations, "_SHARED", {})  # a fresh process's caches
    return tmp_path


def entries(nodes: int, filled: list[tuple[int, int]], seed: int = 0):
    rng = np.random.default_rng(seed)
    data = rng.random((nodes, 4, *SHAPE), dtype=np.float32)
    ready = np.zeros((nodes, 4), dtype=bool)
    for n, h in filled:
        ready[n, h] = True
    return ready, data


def test_a_table_reads_back_bit_for_bit_and_merges_with_another_process(store):
    path = spectrum_store.table_path("tiny", "procedural", "scene", 3, "telephone")
    ready, data = entries(64, [(0, 0), (4, 3)])
    spectrum_store.save(path, ready, data)
    got_ready, got = spectrum_store.load(path, 64, SHAPE)
    assert (got_ready == ready).all()
    assert np.array_equal(got[0, 0], data[0, 0]) and np.array_equal(got[4, 3], data[4, 3])
    # Entries never written take no disk (holes): 2 of 256 entries held.
    assert path.stat().st_blocks * 512 <= 2 * data[0, 0].nbytes + 2 * spectrum_store.PAGE
    # Another process saved entries in between: saving ours keeps theirs too.
    other_ready, other = entries(64, [(2, 1)], seed=1)
    spectrum_store.save(path, other_ready, other)
    mine_ready, mine = entries(64, [(1, 2)], seed=2)
    spectrum_store.save(path, mine_ready, mine)
    union, got = spectrum_store.load(path, 64, SHAPE)
    assert {tuple(x) for x in np.argwhere(union)} == {(0, 0), (4, 3), (2, 1), (1, 2)}
    assert np.array_equal(got[2, 1], other[2, 1]) and np.array_equal(got[1, 2], mine[1, 2])
    assert np.array_equal(got[0, 0], data[0, 0])
    # Another shape or a foreign file is not read (and is replaced when saved).
    assert spectrum_store.load(path, 65, SHAPE) is None
    path.write_bytes(b"not a table" * 100_000)
    assert spectrum_store.load(path, 64, SHAPE) is None
    spectrum_store.save(path, ready, data)
    assert spectrum_store.load(path, 64, SHAPE) is not None


def test_the_store_keeps_under_its_cap_deleting_the_oldest(store, monkeypatch):
    ready, data = entries(64, [(n, h) for n in range(64) for h in range(4)])
    one = data.nbytes  # 2 MiB per full table
    monkeypatch.setenv(spectrum_store.BUDGET_ENV, str(2.5 * one / 2**30))
    paths = [spectrum_store.table_path("tiny", "p", "s", g, "t") for g in range(4)]
    for p in paths:
        monkeypatch.setattr(spectrum_store, "_last_scan", 0.0)
        spectrum_store.save(p, ready, data)
    total, files = spectrum_store.disk_bytes()
    assert total <= 2.5 * one + 4 * spectrum_store.PAGE
    assert paths[-1].exists() and not paths[0].exists()  # the newest kept, the oldest gone
    monkeypatch.setenv(spectrum_store.BUDGET_ENV, "0")  # off: nothing is written
    spectrum_store.save(spectrum_store.table_path("tiny", "p", "s", 9, "t"), ready, data)
    assert not spectrum_store.table_path("tiny", "p", "s", 9, "t").exists()
    monkeypatch.setenv(spectrum_store.BUDGET_ENV, "lots")
    with pytest.raises(ValueError, match="AVNAV_SPECTRA_GB"):
        spectrum_store.budget_bytes()


def test_a_fresh_process_reads_what_an_earlier_one_computed(store, monkeypatch):
    calls = []
    original = ProceduralDataset.rirs_at

    def counted(self, scene_id, source, receivers, headings):
        calls.append(len(receivers))
        return original(self, scene_id, source, receivers, headings)

    monkeypatch.setattr(ProceduralDataset, "rirs_at", counted)
    monkeypatch.setenv("AVNAV_SIM_THREADS", "1")  # counted in this process (not in workers)

    def play() -> np.ndarray:
        env = AudioGoalVectorEnv(num_envs=3, dataset="tiny", split="train", visual="none")
        obs, _ = env.reset(seed=7)
        rng = np.random.default_rng(7)
        seen = [obs["spectrogram"].copy()]
        for _ in range(30):
            obs, *_ = env.step(rng.integers(0, 4, 3))
            seen.append(obs["spectrogram"].copy())
        return np.stack(seen)

    first = play()
    assert sum(calls) > 30
    observations.shared_cache("audio").persist_all()  # what a process does at exit
    monkeypatch.setattr(observations, "_SHARED", {})
    calls.clear()
    second = play()
    assert calls == []  # nothing computed again
    assert np.array_equal(first, second)  # the same observations, bit for bit


def test_prewarmed_tables_equal_first_visits_bit_for_bit(store):
    """The prewarm computes four headings per job; a training step computes one (node,
    heading) at a time: both must give the same numbers, or observations would depend on
    whether a cache was prewarmed."""
    from trainer.sim.env import AudioGoalCore
    from trainer.sim.observations import compute_missing
    from trainer.sim.prewarm import planned_bytes, prewarm_spectra, tables

    core = AudioGoalCore(dataset="tiny", split="val", sounds="heard", visual="none")
    first = tables(core)[:2]
    one_by_one = {}
    for key in first:
        table = core.audio_table(*key)
        compute_missing([(table, n, h) for n in range(0, table.ready.shape[0], 7) for h in (0, 3)])
        one_by_one[key] = table
    written, complete, stopped = prewarm_spectra(core, lambda it: list(it)[:2])  # those two
    assert (written, complete, stopped) == (2, 0, None)
    # The plan the CLI prints before starting: the complete tables' bytes, table by table.
    sizes = [core.audio_table(*key).arrays["spectrogram"].nbytes for key in tables(core)]
    assert planned_bytes(core) == sum(sizes) > 0
    for key, table in one_by_one.items():
        path = spectrum_store.table_path("tiny", "procedural", *key)
        ready, data = spectrum_store.load(path, len(table.ready), core.dataset.spectrogram_shape)
        assert ready.all()
        for n, h in np.argwhere(table.ready):
            assert np.array_equal(data[n, h], table.arrays["spectrogram"][n, h])
