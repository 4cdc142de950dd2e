"""First visits split at the sound: the goal's RIRs computed once for all its sounds, the sound's
part batched, and the spectrograms those of the per-observation path."""

import numpy as np
import pytest

from trainer.sim import observations
from trainer.sim.batched_audio import convolve, full_spectrum, spectrograms
from trainer.sim.datasets import ProceduralDataset
from trainer.sim.env import AudioGoalCore, AudioGoalVectorEnv
from trainer.sim.observations import audio_fft_size, binaural_audio, compute_missing
from trainer.sim.spectrogram import binaural_spectrogram


@pytest.fixture
def fresh(tmp_path, monkeypatch):
    monkeypatch.setenv("AVNAV_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("AVNAV_SPECTRA_GB", "0")  # every spectrogram computed here
    monkeypatch.setattr(observations, "_SHARED", {})


def reference(ds, scene_id: str, goal: int, sound: str, node: int, heading: int) -> np.ndarray:
    """Today's per-observation path: one RIR, ``binaural_audio``, ``binaural_spectrogram``."""
    rir = ds.rirs_at(scene_id, goal, np.array([node]), np.array([heading]))
    clip = ds.sounds.spectrum(sound, audio_fft_size(ds.fs))
    return binaural_spectrogram(binaural_audio(clip, rir, ds.fs))[0]


@pytest.fixture(params=["numpy", "torch"])
def audio(request):
    """The sound's part on numpy and scipy (the default), or in torch (a run on CUDA sets the
    device; "cpu" runs the same code here)."""
    from trainer.sim import batched_audio

    batched_audio.use_device(None if request.param == "numpy" else "cpu")
    yield request.param
    batched_audio.use_device(None)


@pytest.mark.parametrize("family", ["tiny", "replica-like", "mp3d-like"])
def test_batched_first_visits_equal_the_per_observation_path_on_200_poses(fresh, audio, family):
    core = AudioGoalCore(dataset=family, split="val", sounds="unheard", visual="none")
    ds = core.dataset
    rng = np.random.default_rng(41)
    jobs, poses = [], []
    for scene_id in core.scene_ids[:2]:
        nodes = ds.scene(scene_id).graph.num_nodes
        goals = rng.choice(nodes, size=3, replace=False)
        for _ in range(100):
            # Few goals and nodes, several sounds: RIRs are shared between sounds and the
            # batches mix sounds, as an unheard step does.
            pose = (scene_id, int(rng.choice(goals)), str(rng.choice(core.sound_names[:4])))
            node, heading = int(rng.integers(min(nodes, 40))), int(rng.integers(4))
            poses.append((*pose, node, heading))
            jobs.append((core.audio_table(*pose), node, heading))
    for i in range(0, len(jobs), 32):  # a vector step's worth at a time
        compute_missing(jobs[i : i + 32])
    worst = 0.0
    for (table, node, heading), pose in zip(jobs, poses, strict=True):
        got = table.arrays["spectrogram"][node, heading]
        worst = max(worst, float(np.abs(got - reference(ds, *pose)).max()))
    assert worst < 1e-4  # log1p units; numpy: the same numbers (0.0); torch: ~1e-6


def test_a_batch_equals_its_rows_alone():
    fs, n = 16000, audio_fft_size(16000)
    rng = np.random.default_rng(0)
    rirs = (rng.standard_normal((5, 2, fs)) * np.exp(-np.arange(fs) / 2000)).astype(np.float32)
    halves = [np.fft.rfft(rng.standard_normal(fs), n) for _ in range(2)]
    clips = [full_spectrum(halves[i % 2], n) for i in range(5)]
    audio = convolve(rirs, clips, fs)
    specs = spectrograms(rirs, clips, fs)
    for i in range(5):
        alone = binaural_audio(halves[i % 2], rirs[i : i + 1], fs)[0]
        assert np.abs(audio[i] - alone).max() <= 1e-6 * np.abs(alone).max()
        assert np.abs(specs[i] - binaural_spectrogram(alone)).max() < 1e-4


def test_a_goal_s_rirs_are_computed_once_for_all_its_sounds(fresh, monkeypatch):
    calls = []
    original = ProceduralDataset.rirs_at

    def counted(self, scene_id, source, receivers, headings):
        calls.append(len(receivers))
        return original(self, scene_id, source, receivers, headings)

    monkeypatch.setattr(ProceduralDataset, "rirs_at", counted)
    monkeypatch.setenv("AVNAV_SIM_THREADS", "1")  # counted in this process (not in workers)
    core = AudioGoalCore(dataset="tiny", split="train", sounds="unheard", visual="none")
    scene_id, views = core.scene_ids[0], [(n, h) for n in range(6) for h in (0, 2)]
    first, second = (core.audio_table(scene_id, 3, s) for s in core.sound_names[:2])
    compute_missing([(first, n, h) for n, h in views])
    assert sum(calls) == len(views)
    compute_missing([(second, n, h) for n, h in views])
    assert sum(calls) == len(views)  # the second sound read the goal's RIRs
    assert not np.array_equal(first.arrays["spectrogram"][:6], second.arrays["spectrogram"][:6])
    assert core._rirs.nbytes == len(views) * 2 * core.dataset.fs * 4  # counted in the budget

    # Off ($AVNAV_RIR_CACHE_MB=0), or one sound per goal: each sound computes its own RIRs.
    for budget, sounds in (("0", "unheard"), ("1024", "heard")):
        monkeypatch.setenv("AVNAV_RIR_CACHE_MB", budget)
        monkeypatch.setattr(observations, "_SHARED", {})
        calls.clear()
        core = AudioGoalCore(dataset="tiny", split="train", sounds=sounds, visual="none")
        for sound in (core.sound_names * 2)[:2]:
            table = core.audio_table(scene_id, 3 if sound == core.sound_names[0] else 4, sound)
            compute_missing([(table, n, h) for n, h in views])
        assert sum(calls) == 2 * len(views) and core._rirs.nbytes == 0


def test_unheard_rollouts_do_not_depend_on_threads_or_the_rir_cache(fresh, monkeypatch):
    def rollout(threads: str, rir_mb: str, processes: str = "1") -> list:
        monkeypatch.setenv("AVNAV_SIM_THREADS", threads)
        monkeypatch.setenv("AVNAV_SIM_PROCESSES", processes)
        monkeypatch.setenv("AVNAV_RIR_CACHE_MB", rir_mb)
        monkeypatch.setattr(observations, "_SHARED", {})
        env = AudioGoalVectorEnv(num_envs=8, dataset="tiny", split="train", sounds="unheard")
        obs, _ = env.reset(seed=5)
        frames, rng = [obs["spectrogram"].copy()], np.random.default_rng(5)
        for _ in range(20):
            obs, *_ = env.step(rng.integers(4, size=8))
            frames.append(obs["spectrogram"].copy())
        return frames

    baseline = rollout("1", "0")
    # (cores, RIR budget MB, worker processes): 3 cores on processes (sim_pool.py) and on
    # threads only, the RIR tables kept or not, a budget that evicts them at once.
    cases = [("3", "0", "1"), ("3", "0", "0"), ("1", "1024", "1"), ("3", "1024", "1")]
    for case in [*cases, ("3", "1024", "0"), ("2", "1", "1")]:
        for a, b in zip(baseline, rollout(*case), strict=True):
            assert np.array_equal(a, b)


def test_prewarmed_rir_tables_serve_a_fresh_process(tmp_path, monkeypatch):
    from trainer.sim import spectrum_store
    from trainer.sim.prewarm import goals, planned_rir_bytes, prewarm_rirs

    monkeypatch.setenv("AVNAV_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(observations, "_SHARED", {})
    core = AudioGoalCore(dataset="tiny", split="train", sounds="unheard", visual="none")
    ds, two = core.dataset, goals(core)[:2]
    assert planned_rir_bytes(core) > 0
    assert prewarm_rirs(core, lambda makers: list(makers)[:2]) == (2, 0, None)
    assert prewarm_rirs(core, lambda makers: list(makers)[:2]) == (0, 2, None)  # complete
    nodes = ds.scene(two[0][0]).graph.num_nodes
    path = spectrum_store.rir_table_path("tiny", *two[0])
    ready, rirs = spectrum_store.load(path, nodes, (2, ds.fs))
    assert ready.all()  # every (node, heading), bit for bit
    assert np.array_equal(rirs[1, 2], ds.rirs_at(*two[0], np.array([1]), np.array([2]))[0])

    calls = []
    original = ProceduralDataset.rirs_at

    def counted(self, scene_id, source, receivers, headings):
        calls.append(len(receivers))
        return original(self, scene_id, source, receivers, headings)

    monkeypatch.setattr(ProceduralDataset, "rirs_at", counted)
    monkeypatch.setenv("AVNAV_SIM_THREADS", "1")  # counted in this process (not in workers)
    monkeypatch.setattr(observations, "_SHARED", {})  # a fresh process
    core = AudioGoalCore(dataset="tiny", split="train", sounds="unheard", visual="none")
    (scene_id, goal), sound = two[1], core.sound_names[5]
    table = core.audio_table(scene_id, goal, sound)
    compute_missing([(table, n, h) for n in range(5) for h in range(4)])
    assert calls == []  # every RIR read from the store
    for n, h in [(0, 0), (4, 3)]:
        want = reference(ds, scene_id, goal, sound, n, h)
        assert np.array_equal(table.arrays["spectrogram"][n, h], want)


def test_an_evicted_table_is_freed_at_once(fresh, monkeypatch):
    """Tables hold no reference to themselves: dropped, or evicted from their cache, their
    memory goes back without waiting for the cyclic garbage collector."""
    import gc
    import weakref

    monkeypatch.setenv("AVNAV_RIR_CACHE_MB", "0.01")  # one goal's few RIRs at most
    core = AudioGoalCore(dataset="tiny", split="train", sounds="unheard", visual="none")
    scene_id, sound = core.scene_ids[0], core.sound_names[0]
    first = core.audio_table(scene_id, 2, sound)
    compute_missing([(first, 0, 0)])
    spectra, rirs = weakref.ref(first), weakref.ref(first.rirs())
    gc.disable()
    try:
        del first
        assert spectra() is None  # no cycle through its compute function
        second = core.audio_table(scene_id, 3, sound)
        compute_missing([(second, 0, 0)])
        core._rirs.trim()  # over budget: the older goal's table goes
        assert rirs() is None
    finally:
        gc.enable()
