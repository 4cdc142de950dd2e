"""First visits in the simulator's worker processes (trainer/sim/sim_pool.py): the same numbers
as this process computes, really computed there, and workers that never outlive their run."""

import os
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

from trainer.sim import observations, sim_pool
from trainer.sim.datasets import ProceduralDataset
from trainer.sim.env import AudioGoalCore
from trainer.sim.observations import compute_missing


@pytest.fixture
def cold(tmp_path, monkeypatch):
    monkeypatch.setenv("AVNAV_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("AVNAV_SPECTRA_GB", "0")  # every spectrogram computed
    monkeypatch.setattr(observations, "_SHARED", {})
    yield
    sim_pool.shutdown()


def poses(core, count: int, seed: int) -> list:
    """(scene, goal, sound, node, heading) over the split's scenes, a few goals each shared by
    several sounds (as an unheard step has them), and a pose asked twice for two sounds."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        scene_id = core.scene_ids[k % len(core.scene_ids)]
        nodes = core.dataset.scene(scene_id).graph.num_nodes
        goal, node = int(rng.integers(min(nodes, 3))), int(rng.integers(nodes))
        out.append((scene_id, goal, str(rng.choice(core.sound_names[:3])), node, k % 4))
    return out + [(*out[0][:2], core.sound_names[3], *out[0][3:])]


def first_visits(monkeypatch, family: str, cores: str, processes: str, todo: list) -> tuple:
    monkeypatch.setenv("AVNAV_SIM_THREADS", cores)
    monkeypatch.setenv("AVNAV_SIM_PROCESSES", processes)
    monkeypatch.setattr(observations, "_SHARED", {})
    core = AudioGoalCore(
        dataset=family, split="train", sounds="unheard", visual="none", num_agents=2
    )
    jobs = [(core.audio_table(s, g, sound), n, h) for s, g, sound, n, h in todo]
    for i in range(0, len(jobs), 16):
        compute_missing(jobs[i : i + 16])
    spectra = np.stack([t.arrays["spectrogram"][n, h] for t, n, h in jobs])
    rirs = {(s, g, n, h): core._rirs._tables[(family, s, g)] for s, g, _, n, h in todo}
    kept = np.stack([t.arrays["rir"][k[2], k[3]] for k, t in rirs.items()])
    # With workers the goals' RIR tables are in-memory files they write in place.
    assert all(bool(t._files) == core._workers for t in rirs.values())
    return spectra, kept, core._workers


def test_with_a_gpu_for_the_sound_the_workers_send_rirs_only(cold, monkeypatch):
    """A run on CUDA (batched_audio.use_device; "cpu" here runs the same torch code): the
    workers compute the RIRs, in place or back through the pipe, and this process the sound's
    part of every first visit, as one batch on the device: the spectrograms of the numpy path."""
    from trainer.sim import batched_audio

    core = AudioGoalCore(dataset="tiny", split="train", sounds="unheard", visual="none")
    todo = poses(core, 40, seed=7)
    here, here_rirs, _ = first_visits(monkeypatch, "tiny", "1", "1", todo)
    monkeypatch.setenv("AVNAV_SIM_THREADS", "2")
    sim_pool.pool(2).submit(int, 0).result()  # forked before the RIR function fails here
    real_rirs = ProceduralDataset.rirs_at
    monkeypatch.setattr(ProceduralDataset, "rirs_at", lambda *a, **k: 1 / 0)
    on_device = []
    real = batched_audio.spectrograms_torch
    monkeypatch.setattr(batched_audio, "spectrograms_torch",
                        lambda rirs, *a: on_device.append(len(rirs)) or real(rirs, *a))  # fmt: skip
    batched_audio.use_device("cpu")
    try:
        gpu, gpu_rirs, in_files = first_visits(monkeypatch, "tiny", "2", "1", todo)
    finally:
        batched_audio.use_device(None)
    assert in_files and np.array_equal(here_rirs, gpu_rirs)  # the workers' RIRs, kept
    assert sum(on_device) == len(todo)  # every spectrogram was computed here, on the device
    assert np.abs(gpu - here).max() < 1e-4 and np.abs(here).max() > 0  # log1p units
    # A goal that keeps no RIR (no RIR table): the workers send each one back for this batch
    # (new workers, forked with the new setting: the real RIR function again).
    from trainer.sim import audio_tables

    monkeypatch.setattr(ProceduralDataset, "rirs_at", real_rirs)
    monkeypatch.setenv("AVNAV_RIR_CACHE_MB", "0")
    monkeypatch.setattr(observations, "_SHARED", {})
    sent_back = []
    compute_here = audio_tables._compute_here
    monkeypatch.setattr(audio_tables, "_compute_here",
                        lambda jobs, kept, rows, known=None: sent_back.append(len(known or {}))
                        or compute_here(jobs, kept, rows, known))  # fmt: skip
    core = AudioGoalCore(
        dataset="tiny", split="train", sounds="unheard", visual="none", num_agents=2
    )
    jobs = [(core.audio_table(s, g, sound), n, h) for s, g, sound, n, h in todo]
    assert all(t.rirs is None for t, _, _ in jobs)  # nothing to write in place
    on_device.clear()
    batched_audio.use_device("cpu")
    try:
        for i in range(0, len(jobs), 16):
            compute_missing(jobs[i : i + 16])
    finally:
        batched_audio.use_device(None)
    unkept = np.stack([t.arrays["spectrogram"][n, h] for t, n, h in jobs])
    assert sum(on_device) == len(todo) and np.abs(unkept - here).max() < 1e-4
    assert sum(sent_back) == len(todo)  # every RIR came back from a worker


@pytest.mark.parametrize("family", ["tiny", "replica-like", "mp3d-like"])
def test_workers_give_this_process_s_numbers(cold, monkeypatch, family):
    core = AudioGoalCore(dataset=family, split="train", sounds="unheard", visual="none")
    todo = poses(core, 40, seed=len(family))
    here, here_rirs, _ = first_visits(monkeypatch, family, "1", "1", todo)

    # The workers start before the parent's RIR function is replaced by one that fails: the
    # forked workers keep the real one, so any RIR this process computed would raise.
    monkeypatch.setenv("AVNAV_SIM_THREADS", "2")
    sim_pool.pool(2).submit(int, 0).result()

    def not_here(*args, **kwargs):
        raise AssertionError("a RIR was computed in the training process")

    monkeypatch.setattr(ProceduralDataset, "rirs_at", not_here)
    workers, worker_rirs, in_files = first_visits(monkeypatch, family, "2", "1", todo)
    assert in_files  # the RIRs were written in place by the workers
    assert np.array_equal(here, workers)  # bit for bit
    assert np.array_equal(here_rirs, worker_rirs)  # the RIRs came back to the goals' tables
    assert np.abs(here).max() > 0


def test_one_agent_starts_no_workers(cold, monkeypatch):
    """A single agent asks for one observation at a time (the dashboard's frames, videos):
    no pool of idle processes for it; a batch of agents starts one."""
    monkeypatch.setenv("AVNAV_SIM_THREADS", "2")
    monkeypatch.setenv("AVNAV_SIM_PROCESSES", "1")
    sim_pool.shutdown()
    AudioGoalCore(dataset="tiny", split="val", sounds="unheard")
    assert sim_pool._POOL is None
    AudioGoalCore(dataset="tiny", split="val", sounds="unheard", num_agents=4)
    assert sim_pool._POOL is not None and len(sim_pool._POOL[1]._processes) == 2


def test_bad_processes_setting_is_refused(monkeypatch):
    monkeypatch.setenv("AVNAV_SIM_PROCESSES", "yes")
    with pytest.raises(ValueError, match=r"AVNAV_SIM_PROCESSES='yes' must be auto, 0 or 1"):
        AudioGoalCore(dataset="tiny", split="val")


def test_a_killed_worker_costs_the_speed_not_the_run(cold, monkeypatch):
    core = AudioGoalCore(dataset="tiny", split="train", sounds="unheard", visual="none")
    todo = poses(core, 24, seed=7)
    here, *_ = first_visits(monkeypatch, "tiny", "1", "1", todo)
    executor = sim_pool.pool(2)
    assert executor is not None
    executor.submit(int, 0).result()  # the workers are up
    for pid in list(executor._processes):
        os.kill(pid, signal.SIGKILL)
    time.sleep(0.5)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        after, *_ = first_visits(monkeypatch, "tiny", "2", "1", todo)
    assert any("simulator worker process died" in str(w.message) for w in caught)
    assert np.array_equal(here, after)
    assert sim_pool.pool(2) is None  # this process computes them from now on


CHILD = """
import os, sys
os.environ.update(AVNAV_SIM_THREADS="2", AVNAV_SIM_PROCESSES="1")
from trainer.sim import sim_pool
executor = sim_pool.pool(2)
executor.submit(int, 0).result()
print(" ".join(str(p) for p in executor._processes), flush=True)
sys.stdin.read()
"""


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[1][0] != "Z"  # a zombie has exited
    except FileNotFoundError:
        return False


def test_workers_exit_when_their_run_is_killed(tmp_path):
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "AVNAV_CACHE": str(tmp_path)},
    )
    pids = [int(p) for p in child.stdout.readline().split()]
    assert len(pids) == 2 and all(alive(p) for p in pids)
    child.kill()  # SIGKILL: no handler, no atexit in the run
    child.wait()
    deadline = time.monotonic() + 5
    while any(alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(alive(p) for p in pids)


def test_the_audio_device_setting_is_checked(monkeypatch):
    """$AVNAV_SIM_AUDIO_DEVICE: auto (a CUDA run hears on its GPU) or cpu; anything else is
    said, naming the variable, before a run starts."""
    from trainer.config import ConfigError
    from trainer.train import audio_on_gpu

    monkeypatch.delenv("AVNAV_SIM_AUDIO_DEVICE", raising=False)
    assert audio_on_gpu()
    monkeypatch.setenv("AVNAV_SIM_AUDIO_DEVICE", "cpu")
    assert not audio_on_gpu()
    monkeypatch.setenv("AVNAV_SIM_AUDIO_DEVICE", "gpu")
    with pytest.raises(ConfigError, match=r"\$AVNAV_SIM_AUDIO_DEVICE='gpu' must be auto or cpu"):
        audio_on_gpu()
