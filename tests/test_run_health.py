"""Run health: system metrics per run, a diverging run (NaN loss) that fails and resumes from
its last good checkpoint, and a training process killed by SIGKILL (issue 44, parts 1 and 3)."""

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from test_worker import worker_env

from backend.executors import LocalJob
from backend.settings import load_settings
from backend.stalls import StallWatch
from backend.store import Store
from backend.worker import LOG_FILE, Worker, _Claim
from trainer.checkpoint import list_checkpoints, load_checkpoint
from trainer.presets import preset_config
from trainer.tracking import SYSTEM_METRICS
from trainer.train import FAULT_NAN_AT_UPDATE

ROOT = Path(__file__).resolve().parents[1]
CORES = os.cpu_count() or 1
ALWAYS = {k for k in SYSTEM_METRICS if "/gpu" not in k}  # all but the GPUs' (none here)


@pytest.fixture
def env(tmp_path):
    # test_worker's, with a system sample every update of a smoke run.
    return worker_env(tmp_path) | {"AVNAV_SYSTEM_INTERVAL": "0.2"}


def avnav(env, *args):
    return subprocess.run(
        [sys.executable, "-m", "backend", *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


def work(env, log: Path) -> None:
    """A worker that trains what is queued and exits."""
    with open(log, "a") as f:
        r = subprocess.run(
            [sys.executable, "-m", "backend", "worker", "--exit-when-idle"],
            cwd=ROOT, env=env, stdout=f, stderr=subprocess.STDOUT, timeout=600,
        )  # fmt: skip
    assert r.returncode == 0, log.read_text()[-3000:]


def updates(store: Store, run_id: int, key: str) -> list[int]:
    return [u for u, _, _ in store.series(run_id, key)]


def test_a_nan_loss_fails_the_run_keeps_its_checkpoint_and_resumes_with_a_new_lr(env, tmp_path):
    short = ("num_updates=4", "rollout_steps=4", "test_episodes=0", "eval_episodes=1")
    r = avnav(env, "submit", "--preset", "smoke", *(a for s in short for a in ("--set", s)))
    assert r.returncode == 0, r.stderr
    store = Store(env["AVNAV_DATABASE_URL"])
    work({**env, FAULT_NAN_AT_UPDATE: "3"}, tmp_path / "worker.log")

    run = store.get_run(1)
    assert run.status == "failed"
    assert run.error.startswith("loss became NaN at update 3;"), run.error
    assert "last good checkpoint, update 2, is kept" in run.error
    assert "Traceback" not in run.error  # the reason, not a stack
    # Nothing of the bad update was logged or checkpointed: update 2's checkpoint is the last,
    # and its weights are finite.
    assert updates(store, 1, "loss/value") == [1, 2]
    kept = list_checkpoints(run.run_dir)
    assert [u for u, _ in kept] == [2]
    weights = load_checkpoint(kept[-1][1])["model"]
    assert all(torch.isfinite(w).all() for w in weights.values() if w.is_floating_point())

    # Part 1 on the same run: its system series, and the machine it ran on.
    for key in ALWAYS:
        assert updates(store, 1, key), key
    cpu = [v for _, _, v in store.series(1, "system/cpu_percent")]
    assert all(0 <= v <= 100 * CORES for v in cpu), cpu
    assert all(v > 0 for _, _, v in store.series(1, "system/rss_mb"))
    assert all(0 <= v <= 1 for _, _, v in store.series(1, "system/sim_wait_share"))
    assert run.machine["cores"] == CORES and run.machine["cpu_model"]
    assert "sse2" in run.machine["cpu_flags"] or sys.platform != "linux"

    # A resume cannot change what the checkpoint fixes, and a bad value is refused; either way
    # the run stays failed.
    for bad, said in (("num_envs=4", "a resume cannot change"), ("lr=-1", "lr"),
                      ("nope=1", "unknown field")):  # fmt: skip
        r = avnav(env, "resume", "1", "--set", bad)
        assert r.returncode == 2 and said in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert store.get_run(1).status == "failed"

    r = avnav(env, "resume", "1", "--set", "lr=1e-4")
    assert r.returncode == 0 and "lr=0.0001" in r.stdout, r.stderr
    work(env, tmp_path / "worker.log")  # no fault this time
    run = store.get_run(1)
    assert run.status == "finished", run.error
    assert run.config["lr"] == 1e-4
    assert updates(store, 1, "loss/value") == [1, 2, 3, 4]
    # It went on from update 2 with the new lr (linearly decayed: 1e-4 x (1 - 2/4) at update 3).
    lr = dict((u, v) for u, _, v in store.series(1, "ppo/lr"))
    assert lr[2] == pytest.approx(2.5e-4 * (1 - 1 / 4)) and lr[3] == pytest.approx(5e-5)


def test_resume_through_the_api_takes_only_the_fields_a_resume_may_change(client, store):
    (run_id,) = store.create_runs([preset_config("smoke")])
    store.finish(run_id, "failed", error="loss became NaN at update 3")
    r = client.post(f"/api/runs/{run_id}/resume", json={"config": {"num_envs": 4}})
    assert r.status_code == 422 and "num_envs" in r.text
    r = client.post(f"/api/runs/{run_id}/resume", json={"config": {"lr": 0}})
    assert r.status_code == 422 and "lr" in r.text
    assert store.get_run(run_id).status == "failed"
    r = client.post(f"/api/runs/{run_id}/resume", json={"config": {"lr": 1e-4}})
    assert r.status_code == 200 and r.json()["status"] == "queued"
    assert r.json()["config"]["lr"] == 1e-4 and store.get_run(run_id).config["lr"] == 1e-4


def test_a_child_killed_by_sigkill_says_so_with_the_rss_it_had(tmp_path, monkeypatch):
    monkeypatch.setenv("AVNAV_DATABASE_URL", f"sqlite:///{tmp_path / 'experiments.db'}")
    monkeypatch.setenv("AVNAV_RUNS", str(tmp_path / "runs"))
    store = Store(os.environ["AVNAV_DATABASE_URL"])
    (run_id,) = store.create_runs([preset_config("smoke")])
    w = Worker(store, load_settings())
    owner = f"{w.worker_id}/1"
    store.claim(owner)
    run_dir = tmp_path / "runs" / f"run-{run_id}"
    run_dir.mkdir(parents=True)
    store.set_paths(run_id, str(run_dir), str(run_dir / "recording.rrd"))
    # A stand-in for a training process that holds 200 MiB when the OOM killer ends it.
    hog = (
        "x = bytearray(200 * 2**20); x[::4096] = b'1' * len(x[::4096]); print('ready', flush=True)"
    )
    process = subprocess.Popen(
        [sys.executable, "-c", f"{hog}\nimport time; time.sleep(120)"], stdout=subprocess.PIPE
    )
    assert process.stdout.readline() == b"ready\n"
    job = LocalJob(run_id, process, run_dir / LOG_FILE)
    w.children[run_id] = _Claim(
        job, owner, run_dir / LOG_FILE, StallWatch(w.stall_policy, time.monotonic())
    )
    assert job.poll() is None and job.rss_mb > 200
    process.kill()
    process.wait()
    w._reap()

    run = store.get_run(run_id)
    assert run.status == "queued"  # a lost attempt: it resumes from its checkpoint
    said = (run_dir / LOG_FILE).read_text()
    assert "killed by SIGKILL (out of memory? RSS was 2" in said and " MB)" in said
    rss = float(said.split("RSS was ")[1].split(" MB")[0])
    assert 200 < rss < 400
    # On its last attempt the run fails, and its error says the same.
    ended = job.poll()
    while (run := store.claim(owner)) is not None:
        w._record_outcome(run, ended)
    run = store.get_run(run_id)
    assert run.status == "failed" and "out of memory? RSS was" in run.error


def test_the_sampler_samples_off_the_training_thread(tmp_path, monkeypatch):
    from trainer.system_metrics import SystemSampler, sampling_interval

    sampler = SystemSampler(0.05, {"system/disk_free_gb": tmp_path}).start()
    try:
        deadline = time.monotonic() + 30
        while (sample := sampler.take()) is None and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        sampler.stop()
    assert sample is not None and set(sample) == ALWAYS - {
        "system/spectra_disk_free_gb", "system/sim_wait_share"
    }  # fmt: skip
    assert sample["system/threads"] >= 2 and sample["system/disk_free_gb"] > 0
    assert sampler.take() is None  # each sample is handed over once
    monkeypatch.setenv("AVNAV_SYSTEM_INTERVAL", "soon")
    with pytest.raises(ValueError, match="AVNAV_SYSTEM_INTERVAL='soon': expected seconds"):
        sampling_interval()
    monkeypatch.setenv("AVNAV_SYSTEM_INTERVAL", "0")
    assert sampling_interval() == 0


def test_gpu_series_come_from_nvml_per_device_and_stop_quietly_on_its_errors(monkeypatch):
    """NVML as nvidia-ml-py exposes it, faked (no GPU here): the keys per device, a device
    matched by its UUID, and an NVMLError that ends only that device's sample."""
    import types

    import pynvml  # noqa: F401  (nvidia-ml-py, a dependency: it imports without a GPU)

    from trainer import system_metrics

    if not torch.cuda.is_available():  # the real thing first: nothing, and no error
        assert system_metrics._Gpus().sample() == {}

    class NVMLError(Exception):
        pass

    failing = set()

    def reading(value):
        def read(handle, *_):
            if handle in failing:
                raise NVMLError("GPU is lost")
            return value

        return read

    nvml = types.SimpleNamespace(
        NVMLError=NVMLError,
        NVML_TEMPERATURE_GPU=0,
        nvmlInit=lambda: None,
        nvmlDeviceGetHandleByUUID=lambda uuid: {"GPU-aaaa": "h0", "GPU-bbbb": "h1"}[uuid],
        nvmlDeviceGetHandleByIndex=lambda i: f"h{i}",
        nvmlDeviceGetUtilizationRates=reading(types.SimpleNamespace(gpu=87)),
        nvmlDeviceGetMemoryInfo=reading(types.SimpleNamespace(used=3 * 2**30)),
        nvmlDeviceGetTemperature=reading(61),
    )
    monkeypatch.setitem(sys.modules, "pynvml", nvml)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    uuids = ["aaaa", "bbbb"]
    props = lambda i: types.SimpleNamespace(uuid=uuids[i])  # noqa: E731
    monkeypatch.setattr(torch.cuda, "get_device_properties", props)
    gpus = system_metrics._Gpus()
    assert gpus.sample() == {
        **{f"system/gpu{i}/util": 87.0 for i in (0, 1)},
        **{f"system/gpu{i}/mem_mb": 3072.0 for i in (0, 1)},
        **{f"system/gpu{i}/temp_c": 61.0 for i in (0, 1)},
    }
    failing.add("h0")
    assert set(gpus.sample()) == {"system/gpu1/util", "system/gpu1/mem_mb", "system/gpu1/temp_c"}

    def no_driver():
        raise NVMLError("NVML Shared Library Not Found")

    monkeypatch.setattr(nvml, "nvmlInit", no_driver)
    assert system_metrics._Gpus().sample() == {}  # no driver: no GPU series, no error
