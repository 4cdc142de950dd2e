"""Simulator throughput and first-visit costs (results go to docs/BENCHMARKS.md).

    python benchmarks/bench_sim.py [--agents 64] [--steps 300] [--json FILE]

Measures, on replica-like val episodes with depth + spectrogram observations:
env steps/s of the single env and of the vector env at 16 and 64 agents with warm caches (a
first pass fills them, the measured pass replays the same actions), the cold rate of that first
pass, first-visit costs (depth/RGB render, RIR, audio + spectrogram) at 44.1 and 16 kHz, scene
generation time, and cache memory per scene. Run it on an idle machine; it pins numerical
libraries and the simulator to one thread so "per core" means one core, then repeats the cold
pass with first visits computed on all cores ($AVNAV_SIM_THREADS).

``--parts unheard`` (issue 41) times unheard first visits on replica-like train (44.1 kHz),
today's per-observation path ("before": one job per observation, RIR, convolution and STFT
each) against the goal's RIR table and the batched sound part ("after"), alternated, in ms per
observation: the whole first visit (a goal whose RIRs are not held) and the sound's part
alone (its RIRs held, as when another sound played at that goal), on one thread and on all
cores; the whole first visit of heard episodes (no RIR kept: the batch only) on one thread;
then a cold vector env (32 unheard agents, episodes of ~50 steps) before and after, in
agent-steps/s, with the share of its spectrograms whose RIR was already held.
``--parts rir-reuse`` counts, without acoustics, how often a whole quick-preset unheard run's
first visits would find their RIR held, in memory budgets of 1-16 GB and in an unbounded store.
``--parts scaling`` (issue 41, part 3) gives first-visit observations/s on one core, on N
threads and on N worker processes (N = 2 and every core), and the cold unheard vector env's
agent-steps/s the same ways. ``--parts pool`` times the same kind of share of 16 whole
first visits in this process, in one worker process alone and in two at once: the pool's own
scaling and what a worker loses against the training process; ``--parts shares`` the step's
first visits with two workers in 1, 2, 4 and 8 shares a worker. ``benchmarks/bench_cores.py``
gives the machine's ceiling for any of these (perfectly parallel work).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "AVNAV_SIM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from contextlib import contextmanager  # noqa: E402

import numpy as np  # noqa: E402
from machine import describe, save  # noqa: E402
from scratch import scratch_folder  # noqa: E402


def machine() -> dict:
    return describe() | {"numpy": np.__version__}


def timed(fn, repeat: int = 5) -> float:
    """Median seconds of ``repeat`` calls."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def vector_rates(agents: int, steps: int) -> dict:
    from trainer.sim.env import AudioGoalEnv, AudioGoalVectorEnv
    from trainer.sim.observations import shared_cache

    kwargs = dict(dataset="replica-like", split="val", visual="depth", audio=True)
    # Forward / left / right only: no episode ends within ``steps`` (< 500), so replaying the
    # same actions revisits exactly the same (node, heading, goal) keys.
    actions = np.random.default_rng(0).integers(1, 4, size=(steps, agents))
    env = AudioGoalVectorEnv(num_envs=agents, copy=False, **kwargs)
    out = {}
    env.reset(seed=0)
    t = time.perf_counter()
    for a in actions:
        env.step(a)
    out["cold_steps_per_s"] = agents * steps / (time.perf_counter() - t)
    cores = len(os.sched_getaffinity(0))
    if cores > 1:
        # The same cold pass with first visits computed on every core (scenes already loaded).
        from trainer.sim import observations

        os.environ["AVNAV_SIM_THREADS"] = str(min(4, cores))
        observations._SHARED.clear()
        env = AudioGoalVectorEnv(num_envs=agents, copy=False, **kwargs)
        env.reset(seed=0)
        t = time.perf_counter()
        for a in actions:
            env.step(a)
        out[f"cold_{min(4, cores)}_threads_steps_per_s"] = (
            agents * steps / (time.perf_counter() - t)
        )
        os.environ["AVNAV_SIM_THREADS"] = "1"
    for n in (agents, 16):
        # Envs of one process share their caches, so this one starts warm.
        env_n = env if n == agents else AudioGoalVectorEnv(num_envs=n, copy=False, **kwargs)
        env_n.reset(seed=0)
        t = time.perf_counter()
        for a in actions[:, :n]:
            env_n.step(a)
        out[f"warm_{n}_steps_per_s"] = n * steps / (time.perf_counter() - t)
    copying = AudioGoalVectorEnv(num_envs=agents, copy=True, **kwargs)
    copying.reset(seed=0)
    t = time.perf_counter()
    for a in actions:
        copying.step(a)
    out[f"warm_{agents}_copy_steps_per_s"] = agents * steps / (time.perf_counter() - t)
    single = AudioGoalEnv(**kwargs)
    single.reset(seed=0)
    t = time.perf_counter()
    for a in actions[:, 0]:
        single.step(int(a))
    out["warm_single_steps_per_s"] = steps / (time.perf_counter() - t)
    out["view_cache_mb"] = shared_cache("views").nbytes / 2**20
    out["audio_cache_mb"] = shared_cache("audio").nbytes / 2**20
    return out


def first_visit_costs(family: str) -> dict:
    """Costs of a node's first visit in ``family`` (all four headings are computed at once)."""
    from trainer.sim.datasets import ProceduralDataset
    from trainer.sim.families import get_family
    from trainer.sim.observations import audio_fft_size, binaural_audio
    from trainer.sim.spectrogram import binaural_spectrogram

    ds = ProceduralDataset(get_family(family))
    scene_id = ds.scene_ids("val")[0]
    graph = ds.scene(scene_id).graph
    nodes = np.arange(0, graph.num_nodes, max(1, graph.num_nodes // 8))[:8]
    goal = int(nodes[-1])
    ds.views(scene_id, nodes[:1], True, False)  # builds the BVH
    ds.acoustics(scene_id)
    rirs = ds.rirs(scene_id, goal, nodes)
    model = ds.acoustics(scene_id)

    def first_rirs():
        model.forget_recent()  # a first visit: no arrivals or tail kept from a call before
        return ds.rirs(scene_id, goal, nodes)

    clip = ds.sounds.spectrum("telephone", audio_fft_size(ds.fs))
    silence = np.zeros((2, ds.fs), dtype=np.float32)
    per_view, per_node = 1e3 / (4 * len(nodes)), 1e3 / len(nodes)
    out = {
        "depth_ms_per_view": per_view * timed(lambda: ds.views(scene_id, nodes, True, False)),
        "depth_rgb_ms_per_view": per_view * timed(lambda: ds.views(scene_id, nodes, True, True)),
        "rir_ms_per_node_4_headings": per_node * timed(first_rirs),
        "rir_ms_per_extra_heading": per_node / 4 * timed(lambda: ds.rirs(scene_id, goal, nodes)),
        "audio_spectrogram_ms_per_node_4_headings": per_node
        * timed(lambda: binaural_spectrogram(binaural_audio(clip, rirs, ds.fs))),
        "spectrogram_ms": 1e3 * timed(lambda: binaural_spectrogram(silence), repeat=20),
    }
    t = time.perf_counter()
    ds.acoustics(ds.scene_ids("val")[1])
    out["acoustic_model_build_ms"] = 1e3 * (time.perf_counter() - t)
    nodes_mean = float(np.mean([ds.scene(s).graph.num_nodes for s in ds.scene_ids("val")]))
    out["nodes_per_scene_mean"] = nodes_mean
    out["depth_cache_mb_per_scene"] = nodes_mean * 4 * 128 * 128 * 4 / 2**20
    out["rgb_cache_mb_per_scene"] = nodes_mean * 4 * 128 * 128 * 3 / 2**20
    spec_bytes = 4 * int(np.prod(ds.spectrogram_shape)) * 4
    out["spectrogram_cache_mb_per_goal"] = nodes_mean * spec_bytes / 2**20
    return {f"{family}/{k}": v for k, v in out.items()}


def todays_audio_table(core, scene_id: str, goal: int, sound: str):
    """``AudioGoalCore.audio_table`` before issue 41 (store off): each (node, heading) one job
    that computes its RIR, convolves it with the clip and takes the STFT."""
    from trainer.sim.observations import NodeTable, audio_fft_size, binaural_audio
    from trainer.sim.spectrogram import binaural_spectrogram

    ds = core.dataset
    n = ds.scene(scene_id).graph.num_nodes

    def compute(nodes, headings):
        rirs = ds.rirs_at(scene_id, goal, nodes, headings)
        clip = ds.sounds.spectrum(sound, audio_fft_size(ds.fs))
        return {"spectrogram": binaural_spectrogram(binaural_audio(clip, rirs, ds.fs))}

    return NodeTable(n, {"spectrogram": (ds.spectrogram_shape, np.dtype(np.float32))}, compute)


def _fresh_first_visits(core) -> None:
    """Forget every RIR, arrival and tail the process holds: the next visits are first visits."""
    from trainer.sim import observations

    observations._SHARED.clear()
    core._rirs = observations.shared_cache("rirs")
    for scene_id in core.scene_ids:
        core.dataset.acoustics(scene_id).forget_recent()


def unheard_first_visits(batch: int = 32, repeats: int = 7) -> dict:
    """ms per observation of a step's ``batch`` first visits, each at its own goal with its own
    unheard train sound (one view each), before and after issue 41: the whole first visit, and
    the sound's part alone (before: the per-observation convolution and STFT on RIRs computed
    beforehand; after: a second sound at the same goals and views, their RIRs held)."""
    from trainer.sim.batched_audio import full_spectrum, spectrograms_in_parallel
    from trainer.sim.env import AudioGoalCore
    from trainer.sim.observations import (
        audio_fft_size,
        binaural_audio,
        compute_missing,
        in_parallel,
        sim_threads,
    )
    from trainer.sim.spectrogram import binaural_spectrogram

    core = AudioGoalCore(dataset="replica-like", split="train", sounds="unheard", visual="none")
    rng = np.random.default_rng(41)
    poses = []
    for _ in range(batch):
        scene_id = core.scene_ids[int(rng.integers(len(core.scene_ids)))]
        nodes = core.dataset.scene(scene_id).graph.num_nodes
        sounds = rng.choice(core.sound_names, size=2, replace=False)
        pose = (scene_id, int(rng.integers(nodes)), int(rng.integers(nodes)), int(rng.integers(4)))
        poses.append((*pose, [str(s) for s in sounds]))
    for scene_id in core.scene_ids:
        core.dataset.acoustics(scene_id)  # built once per process, not timed

    def timed_jobs(make, sound: int) -> float:
        jobs = [(make(core, s, g, sounds[sound]), n, h) for s, g, n, h, sounds in poses]
        t = time.perf_counter()
        compute_missing(jobs)
        return 1e3 * (time.perf_counter() - t) / batch

    def after(core, scene_id, goal, sound):
        return core.audio_table(scene_id, goal, sound)

    # Today's sound part alone: the per-observation functions on RIRs computed beforehand.
    ds = core.dataset
    rirs = [ds.rirs_at(s, g, np.array([n]), np.array([h])) for s, g, n, h, _ in poses]
    clips = [ds.sounds.spectrum(sounds[1], audio_fft_size(ds.fs)) for *_, sounds in poses]

    def todays_sound_part() -> float:
        t = time.perf_counter()
        in_parallel(
            lambda i: binaural_spectrogram(binaural_audio(clips[i], rirs[i], ds.fs)),
            list(range(batch)),
        )
        return 1e3 * (time.perf_counter() - t) / batch

    # The batched sound part alone, on the same RIRs and sounds (no tables).
    stacked = np.concatenate(rirs)
    full = [full_spectrum(c, audio_fft_size(ds.fs)) for c in clips]

    def batched_sound_part() -> float:
        t = time.perf_counter()
        spectrograms_in_parallel(stacked, full, ds.fs, in_parallel, sim_threads())
        return 1e3 * (time.perf_counter() - t) / batch

    out = {}
    cores = len(os.sched_getaffinity(0))
    for make in (todays_audio_table, after):  # untimed: FFT plans, first page faults
        _fresh_first_visits(core)
        timed_jobs(make, 0)
    runs: dict[str, list[float]] = {}
    for _ in range(repeats):  # every configuration in turn: the VM's speed drifts
        for threads in sorted({1, cores}):
            os.environ["AVNAV_SIM_THREADS"] = str(threads)
            _fresh_first_visits(core)
            runs.setdefault(f"{threads}_threads/before_whole", []).append(
                timed_jobs(todays_audio_table, 0)
            )
            runs.setdefault(f"{threads}_threads/before_sound_part", []).append(todays_sound_part())
            runs.setdefault(f"{threads}_threads/after_sound_part_no_tables", []).append(
                batched_sound_part()
            )
            _fresh_first_visits(core)
            runs.setdefault(f"{threads}_threads/after_whole", []).append(timed_jobs(after, 0))
            # The same views with a second sound: the goals' RIRs are held.
            runs.setdefault(f"{threads}_threads/after_sound_part", []).append(timed_jobs(after, 1))
            # What keeping the RIRs costs a first visit: the same with none kept.
            os.environ["AVNAV_RIR_CACHE_MB"] = "0"
            _fresh_first_visits(core)
            runs.setdefault(f"{threads}_threads/after_whole_rirs_not_kept", []).append(
                timed_jobs(after, 0)
            )
            del os.environ["AVNAV_RIR_CACHE_MB"]
            _fresh_first_visits(core)
    for k, v in runs.items():
        out[f"unheard/{k}_ms_per_obs"] = float(np.median(v))
        out[f"unheard/{k}_ms_per_obs_runs"] = [round(x, 2) for x in v]
    # Heard (one sound per goal: no RIR kept, the batch only), whole first visits, one thread.
    os.environ["AVNAV_SIM_THREADS"] = "1"
    heard = AudioGoalCore(dataset="replica-like", split="train", sounds="heard", visual="none")
    for _ in range(repeats):
        for label, make in (("before", todays_audio_table), ("after", after)):
            _fresh_first_visits(heard)
            jobs = [(make(heard, s, g, "telephone"), n, h) for s, g, n, h, _ in poses]
            t = time.perf_counter()
            compute_missing(jobs)
            runs.setdefault(f"heard_1_thread/{label}_whole", []).append(
                1e3 * (time.perf_counter() - t) / batch
            )
    for label in ("before", "after"):
        v = runs[f"heard_1_thread/{label}_whole"]
        out[f"heard/1_thread/{label}_whole_ms_per_obs"] = float(np.median(v))
        out[f"heard/1_thread/{label}_whole_ms_per_obs_runs"] = [round(x, 2) for x in v]
    out.update(unheard_vector_rates(core, cores))
    os.environ["AVNAV_SIM_THREADS"] = "1"
    return out


def unheard_vector_rates(core, threads: int, agents: int = 32, steps: int = 60) -> dict:
    """Agent-steps/s of a cold vector env on unheard train episodes, before and after."""
    from trainer.sim.audio_tables import SpectrogramTable
    from trainer.sim.env import AudioGoalCore, AudioGoalVectorEnv

    os.environ["AVNAV_SIM_THREADS"] = str(threads)
    rng = np.random.default_rng(0)
    # Forward / left / right, STOP with probability 0.02: episodes of ~50 steps.
    actions = rng.integers(1, 4, size=(steps, agents))
    actions[rng.random((steps, agents)) < 0.02] = 0
    kwargs = dict(dataset="replica-like", split="train", sounds="unheard", visual="none")
    held = {"jobs": 0, "rirs_held": 0}
    compute_jobs = SpectrogramTable.compute_jobs.__func__

    def counted(cls, jobs):
        held["jobs"] += len(jobs)
        held["rirs_held"] += sum(t.rirs is not None and t.rirs().ready[n, h] for t, n, h in jobs)
        return compute_jobs(cls, jobs)

    out, rates = {}, {"before": [], "after": []}
    original = AudioGoalCore.audio_table
    try:
        SpectrogramTable.compute_jobs = classmethod(counted)
        for _ in range(3):
            for label in ("before", "after"):
                AudioGoalCore.audio_table = original if label == "after" else todays_audio_table
                _fresh_first_visits(core)
                env = AudioGoalVectorEnv(num_envs=agents, copy=False, **kwargs)
                env.reset(seed=0)
                t = time.perf_counter()
                for a in actions:
                    env.step(a)
                rates[label].append(agents * steps / (time.perf_counter() - t))
    finally:
        AudioGoalCore.audio_table = original
        SpectrogramTable.compute_jobs = classmethod(compute_jobs)
    for label, v in rates.items():
        key = f"unheard/vector_{agents}_cold_{threads}_threads/{label}_steps_per_s"
        out[key] = float(np.median(v))
        out[f"{key}_runs"] = [round(x) for x in v]
    out["unheard/vector_share_of_spectrograms_with_rir_held"] = held["rirs_held"] / max(
        1, held["jobs"]
    )
    return out


@contextmanager
def _settings(**values: str | None):
    """$AVNAV_* settings for a part (None: unset), the ones before put back after."""
    before = {k: os.environ.get(k) for k in values}

    def put(pairs: dict) -> None:
        for k, v in pairs.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v

    put(values)
    try:
        yield
    finally:
        put(before)


@contextmanager
def first_visit_bench(workers: int):
    """For the parts that time first visits across cores: a replica-like train core (two
    agents, unheard, no vision) made with ``workers`` simulator processes asked for, so that
    its RIR tables are the files the workers fill in place, as a training run's are (made with
    this script's one thread they would be plain maps, and the workers would send every RIR
    back through the pipe, which training with processes never does); the scenes' acoustic
    models and the sounds' spectra built here and in each worker, as a run's first minutes
    do; first visits computed, never read from a store. Yields the core; after, the workers
    stop, what this process holds is forgotten and the settings are put back."""
    from trainer.sim import observations, sim_pool
    from trainer.sim.env import AudioGoalCore
    from trainer.sim.observations import audio_fft_size

    with _settings(AVNAV_SPECTRA_GB="0", AVNAV_SIM_THREADS=str(workers), AVNAV_SIM_PROCESSES="1"):
        try:
            # The workers fork here, in the core's constructor, before any table exists.
            core = AudioGoalCore(
                dataset="replica-like", split="train", sounds="unheard", visual="none",
                num_agents=2,
            )  # fmt: skip
            for scene_id in core.scene_ids:
                core.dataset.acoustics(scene_id)
            for sound in core.sound_names:  # a run makes each clip's spectrum once a process
                core.dataset.sounds.spectrum(sound, audio_fft_size(core.dataset.fs))
            if workers > 1:
                args = [(core._dataset_args, core.scene_ids, list(core.sound_names), 2.0)]
                ready = sim_pool.submit(workers, sim_pool.prepare, args * workers)
                assert ready is not None, "no simulator worker processes"
                assert len({f.result() for f in ready}) == workers  # each on its own worker
            yield core
        finally:
            sim_pool.shutdown()
            observations._SHARED.clear()


def random_jobs(core, rng, n: int) -> list:
    """``n`` first visits (table, node, heading), each at its own random goal, listener,
    heading and train sound of ``core``."""
    jobs = []
    for _ in range(n):
        scene_id = core.scene_ids[int(rng.integers(len(core.scene_ids)))]
        nodes = core.dataset.scene(scene_id).graph.num_nodes
        sound = str(core.sound_names[int(rng.integers(len(core.sound_names)))])
        table = core.audio_table(scene_id, int(rng.integers(nodes)), sound)
        jobs.append((table, int(rng.integers(nodes)), int(rng.integers(4))))
    return jobs


def _timed_ms(fn, n: int) -> float:
    """ms per item of ``fn()`` doing ``n`` items."""
    t = time.perf_counter()
    fn()
    return 1e3 * (time.perf_counter() - t) / n


def pool_efficiency(share: int = 16, repeats: int = 9) -> dict:
    """The pool's own scaling (issue 41, part 3): a share of ``share`` whole unheard first
    visits (new poses every time; RIRs written into the goals' tables in place) through the
    workers' function, ``sim_pool.first_visits``, in this process, in one worker alone and in
    two workers at once (a share each); alternated within each round, medians in ms a share.
    Two workers over one is the pool's scaling; this process over one worker what running the
    same function in a worker costs (pickles, the table files' maps). A worker's caches are not
    cleared between rounds (a goal met again may find its paths held; this process forgets)."""
    from trainer.sim import audio_tables, sim_pool

    rng = np.random.default_rng(5)
    with first_visit_bench(2) as core:
        executor = sim_pool.pool(2)

        def requests() -> tuple:
            jobs = random_jobs(core, rng, share)
            kept = [table.rirs() for table, _, _ in jobs]
            out = []
            for i, (table, node, heading) in enumerate(jobs):
                spec, scene_id, goal, _ = table.source
                key = (spec, scene_id, goal, node, heading)
                out.append(audio_tables._request(key, [i], jobs, kept))
            return spec, out

        def here() -> float:
            _fresh_first_visits(core)
            spec, r = requests()
            return _timed_ms(lambda: sim_pool.first_visits(spec, r), 1)

        def workers(n: int) -> float:
            args = [requests() for _ in range(n)]

            def together() -> None:
                for f in [executor.submit(sim_pool.first_visits, *a) for a in args]:
                    f.result()

            return _timed_ms(together, 1)

        cases = {"this_process": here, "1_worker": lambda: workers(1),
                 "2_workers": lambda: workers(2)}  # fmt: skip
        runs: dict[str, list[float]] = {k: [] for k in cases}
        for r in range(repeats + 2):  # two untimed rounds first
            for name in list(cases)[:: 1 if r % 2 else -1]:
                ms = cases[name]()
                if r >= 2:
                    runs[name].append(ms)
    med = {k: float(np.median(v)) for k, v in runs.items()}
    out = {f"pool/{k}_ms_per_{share}": m for k, m in med.items()}
    out |= {f"pool/{k}_runs": [round(x, 1) for x in v] for k, v in runs.items()}
    out["pool/2_workers_over_1_worker"] = 2 * med["1_worker"] / med["2_workers"]
    out["pool/2_workers_over_this_process"] = 2 * med["this_process"] / med["2_workers"]
    out["pool/1_worker_over_this_process"] = med["this_process"] / med["1_worker"]
    return out


def shares_per_worker(batch: int = 32, repeats: int = 14, counts=(1, 2, 4, 8)) -> dict:
    """A step's ``batch`` unheard first visits (each at its own goal, pose and train sound, new
    every round) through compute_missing on one core and with two worker processes in 1, 2, 4
    and 8 shares a worker (audio_tables.SHARES_PER_WORKER), alternated within each round;
    ms per observation (medians) and each over one core."""
    from trainer.sim import audio_tables
    from trainer.sim.observations import compute_missing

    rng = np.random.default_rng(3)
    kept = audio_tables.SHARES_PER_WORKER
    cases = [None, *counts]  # None: one core, in this process
    runs: dict = {c: [] for c in cases}
    with first_visit_bench(2) as core:
        try:
            for r in range(repeats + 2):  # two untimed rounds first
                for c in cases[:: 1 if r % 2 else -1]:
                    one = c is None
                    os.environ["AVNAV_SIM_THREADS"] = "1" if one else "2"
                    os.environ["AVNAV_SIM_PROCESSES"] = "0" if one else "1"
                    audio_tables.SHARES_PER_WORKER = c or kept
                    _fresh_first_visits(core)
                    jobs = random_jobs(core, rng, batch)
                    ms = _timed_ms(lambda jobs=jobs: compute_missing(jobs), batch)
                    if r >= 2:
                        runs[c].append(ms)
        finally:
            audio_tables.SHARES_PER_WORKER = kept
    one = float(np.median(runs[None]))
    out = {"shares/1_core_ms_per_obs": one}
    for c in counts:
        ms = float(np.median(runs[c]))
        out[f"shares/{c}_a_worker_ms_per_obs"] = ms
        out[f"shares/{c}_a_worker_over_1_core"] = one / ms
    return out


def first_visit_scaling(batch: int = 32, repeats: int = 15, steps: int = 60) -> dict:
    """First-visit observations/s at 1, 2, ... cores (issue 41, part 3): a step's ``batch``
    unheard first visits, each at its own goal, pose and train sound (new ones every round: no
    RIR, arrival or tail held anywhere), computed in this process on one core, on N threads
    ($AVNAV_SIM_PROCESSES=0) and by N worker processes (sim_pool.py); then the cold vector env
    (``batch`` unheard agents, ``steps`` steps) in agent-steps/s the same three ways.
    Configurations alternate within each round (the VM's speed drifts); medians."""
    from trainer.sim.env import AudioGoalVectorEnv
    from trainer.sim.observations import compute_missing

    cores = len(os.sched_getaffinity(0))
    counts = sorted({2, cores} if cores > 1 else {1})
    configs = [("1_core", "1", "0")]
    for n in counts:
        configs += [(f"{n}_threads", str(n), "0"), (f"{n}_processes", str(n), "1")]
    rng = np.random.default_rng(3)
    actions = rng.integers(1, 4, size=(steps, batch))
    actions[rng.random((steps, batch)) < 0.02] = 0  # STOP now and then: episodes of ~50 steps

    def vector(seed: int) -> float:
        env = AudioGoalVectorEnv(
            num_envs=batch,
            copy=False,
            dataset="replica-like",
            split="train",
            sounds="unheard",
            visual="none",
        )
        env.reset(seed=seed)
        t = time.perf_counter()
        for a in actions:
            env.step(a)
        return batch * steps / (time.perf_counter() - t)

    runs: dict[str, list[float]] = {}
    with first_visit_bench(max(counts)) as core:

        def use(cores_: str, processes: str) -> None:
            os.environ["AVNAV_SIM_THREADS"] = cores_
            os.environ["AVNAV_SIM_PROCESSES"] = processes
            _fresh_first_visits(core)

        def whole() -> float:
            jobs = random_jobs(core, rng, batch)
            return _timed_ms(lambda: compute_missing(jobs), batch)

        for _ in range(3):  # untimed: FFT plans, first page faults
            for _, cores_, processes in configs:
                use(cores_, processes)
                whole()
        for r in range(repeats):
            for label, cores_, processes in configs:
                use(cores_, processes)
                runs.setdefault(f"{label}/whole_ms_per_obs", []).append(whole())
            for label, cores_, processes in configs:
                if r < 3:  # a vector pass takes ~10 s a configuration
                    use(cores_, processes)
                    runs.setdefault(f"{label}/vector_{batch}_cold_steps_per_s", []).append(
                        vector(seed=100 + r)
                    )
    out = {}
    for k, v in runs.items():
        out[f"scaling/{k}"] = float(np.median(v))
        out[f"scaling/{k}_runs"] = [round(x, 2) for x in v]
    one = out["scaling/1_core/whole_ms_per_obs"]
    for label, _, _ in configs:
        ms = out[f"scaling/{label}/whole_ms_per_obs"]
        out[f"scaling/{label}/first_visits_per_s"] = 1e3 / ms
        out[f"scaling/{label}/speedup_over_1_core"] = one / ms
    return out


def rir_reuse(frames: int = 409_600, oracle: float = 0.8, agents: int = 32) -> dict:
    """How often an unheard training run's first-visit spectrogram finds its goal's RIR held.

    No acoustics, only the bookkeeping: ``agents`` rows on replica-like train episodes (the
    trainer's sampler), each action the oracle's with probability ``oracle`` (else forward,
    left or right; STOP at the goal), for ``frames`` agent-steps (the quick preset's 409,600).
    Every (goal, sound, node, heading) met for the first time is a first visit; its RIR is held
    if its (goal, node, heading) was computed before and its goal's RIR table is still within a
    budget of 1, 4 or 16 GB (least recently used goals go first, 353 KB per RIR) or within an
    unbounded store.
    """
    from collections import OrderedDict

    from trainer.sim.agents import oracle_action
    from trainer.sim.env import AudioGoalCore

    core = AudioGoalCore(
        dataset="replica-like",
        split="train",
        sounds="unheard",
        visual="none",
        audio=False,
        num_agents=agents,
    )
    rng = np.random.default_rng(0)
    per_rir = 2 * core.dataset.fs * 4
    budgets = {f"{gb}_gb": gb * 2**30 // per_rir for gb in (1, 4, 16)}
    held = {k: OrderedDict() for k in budgets}  # goal -> its (node, heading)s computed
    counts = dict.fromkeys(budgets, 0)
    sizes = dict.fromkeys(budgets, 0)
    seen, ever, ever_hits, first = set(), set(), 0, 0
    for i in range(agents):
        core.start(i, core.next_episode(rng))
    for _ in range(frames // agents):
        for i in range(agents):
            agent = core.agents[i]
            goal, view = (agent.episode.scene_id, agent.episode.goal), (agent.node, agent.heading)
            if (goal, agent.episode.sound, view) not in seen:
                seen.add((goal, agent.episode.sound, view))
                first += 1
                ever_hits += (goal, view) in ever
                ever.add((goal, view))
                for k, cap in budgets.items():
                    table = held[k].setdefault(goal, set())
                    held[k].move_to_end(goal)
                    counts[k] += view in table
                    if view not in table:
                        table.add(view)
                        sizes[k] += 1
                    while sizes[k] > cap and len(held[k]) > 1:
                        sizes[k] -= len(held[k].popitem(last=False)[1])
            if rng.random() < oracle:
                action = oracle_action(core, i)
            else:
                action = int(rng.integers(1, 4))
            _, terminated, truncated = core.step_agent(i, action)
            if terminated or truncated:
                core.start(i, core.next_episode(rng))
    out = {"rir_reuse/first_visits_per_frame": first / frames}
    for k in budgets:
        out[f"rir_reuse/held_in_{k}"] = counts[k] / first
    out["rir_reuse/held_if_all_kept"] = ever_hits / first
    return out


def generation_costs() -> dict:
    from trainer.sim.families import FAMILIES
    from trainer.sim.floorplan import generate_floor_plan
    from trainer.sim.mesh import build_mesh
    from trainer.sim.scene import graph_from_plan

    out = {}
    for name, fam in FAMILIES.items():
        t = time.perf_counter()
        for i in range(4):
            plan = generate_floor_plan(fam, i)
            graph_from_plan(plan)
            build_mesh(plan, np.random.default_rng(i))
        out[f"{name}/generate_ms_per_scene"] = 1e3 * (time.perf_counter() - t) / 4
    return out


PARTS = ("generation", "first-visit", "vector", "unheard", "rir-reuse", "scaling", "pool", "shares")


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--agents", type=int, default=64)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--json", help="also write the results to this file")
    parser.add_argument(
        "--keep-cache", action="store_true", help="use $AVNAV_CACHE instead of a fresh one"
    )
    parser.add_argument(
        "--parts",
        default=",".join(PARTS),
        help=f"comma list of {', '.join(PARTS)} (default: all)",
    )
    args = parser.parse_args()
    parts = set(args.parts.split(","))
    unknown = parts - set(PARTS)
    if unknown:
        parser.error(f"--parts: unknown {sorted(unknown)}")
    if not args.keep_cache:
        os.environ["AVNAV_CACHE"] = str(scratch_folder("avnav-bench-"))
    results = {"machine": machine()}
    print("machine:", json.dumps(results["machine"]))
    for label, fn in (
        ("generation", generation_costs),
        (
            "first-visit",
            lambda: {**first_visit_costs("replica-like"), **first_visit_costs("mp3d-like")},
        ),
        ("vector", lambda: vector_rates(args.agents, args.steps)),
        ("unheard", unheard_first_visits),
        ("rir-reuse", rir_reuse),
        ("scaling", first_visit_scaling),
        ("pool", pool_efficiency),
        ("shares", shares_per_worker),
    ):
        if label not in parts:
            continue
        t = time.perf_counter()
        part = fn()
        results.update(part)
        print(f"\n## {label} ({time.perf_counter() - t:.0f} s)")
        for k, v in part.items():
            print(f"{k:>55}: {v}" if isinstance(v, list) else f"{k:>55}: {v:,.2f}")
    save(results, args.json)


if __name__ == "__main__":
    main()
