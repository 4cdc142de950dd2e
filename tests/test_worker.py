"""Workers on one SQLite file: parallel claims, crash recovery, cancel and SIGTERM."""

import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest
import torch
from conftest import training_processes

from backend.store import Store
from trainer.hardware import native_bf16

ROOT = Path(__file__).resolve().parents[1]


def worker_env(tmp_path) -> dict:
    """What a worker and its runs get in these tests: a database and run folder of the test's
    own, a quick heartbeat, one torch thread a run."""
    return {
        **os.environ,
        "AVNAV_DATABASE_URL": f"sqlite:///{tmp_path / 'experiments.db'}",
        "AVNAV_RUNS": str(tmp_path / "runs"),
        "AVNAV_HEARTBEAT_INTERVAL": "1",
        "AVNAV_HEARTBEAT_TIMEOUT": "6",
        "AVNAV_TORCH_THREADS": "1",
    }


@pytest.fixture
def env(tmp_path):
    return worker_env(tmp_path)


def avnav(env, *args, check=True):
    r = subprocess.run(
        [sys.executable, "-m", "backend", *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    if check:
        assert r.returncode == 0, r.stderr[-3000:]
    return r


def worker(env, log: Path, *args):
    f = open(log, "w")
    return subprocess.Popen(
        [sys.executable, "-m", "backend", "worker", *args],
        cwd=ROOT,
        env=env,
        stdout=f,
        stderr=subprocess.STDOUT,
    )


def wait_for(predicate, timeout=300, every=0.5):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return True
        time.sleep(every)
    return False


def all_logs(tmp_path: Path) -> str:
    return "\n".join(p.read_text(errors="replace") for p in tmp_path.rglob("*.log"))


def assert_series_complete(store: Store, run_id: int, updates: int) -> None:
    for key in ("train/return", "fusion/beta_v", "loss/value", "perf/fps"):
        got = [u for u, _, _ in store.series(run_id, key)]
        assert got == list(range(1, updates + 1)), (run_id, key, Counter(got))


def test_two_workers_finish_six_runs_exactly_once(env, tmp_path):
    # precision=auto: the worker resolves it when a run starts and records it in the run's row.
    submit = ("submit", "--preset", "smoke", "--seeds", "6", "--set", "precision=auto")
    ids = avnav(env, *submit).stdout.split()
    assert ids == [str(i) for i in range(1, 7)]
    workers = [worker(env, tmp_path / f"worker{i}.log", "--exit-when-idle") for i in range(2)]
    for w in workers:
        assert w.wait(timeout=900) == 0
    store = Store(env["AVNAV_DATABASE_URL"])
    runs = store.list_runs()
    assert [r.status for r in runs] == ["finished"] * 6
    resolved = "bf16" if native_bf16(torch.device("cpu")) else "fp32"
    assert [r.attempts for r in runs] == [1] * 6
    assert len({r.worker_id for r in runs}) == 1  # cleared when they finish
    for r in runs:
        assert_series_complete(store, r.id, 3)
        assert r.config["precision"] == resolved  # recorded when it started
        # What it trained, as its process counted it: within its claim to its end.
        assert 0 < r.trained_seconds <= (r.finished_at - r.started_at).total_seconds() + 0.5
    logs = all_logs(tmp_path)
    assert "database is locked" not in logs.lower()
    started = Counter(
        line.split("run ")[1].split()[0] for line in logs.splitlines() if " started (" in line
    )
    assert sorted(started) == sorted(ids) and set(started.values()) == {1}
    # Both workers took some of the runs.
    assert all("started" in (tmp_path / f"worker{i}.log").read_text() for i in range(2))
    # Each run's log says, for people, what it did: its phases, results, checkpoints, the end.
    log = (Path(env["AVNAV_RUNS"]) / "run-1" / "worker.log").read_text()
    for line in ("building scenes", "val at update", "SPL", "checkpoint at update 3", "finished"):
        assert line in log, (line, log)


def test_a_killed_worker_s_run_resumes_elsewhere_without_gaps(env, tmp_path):
    avnav(
        env,
        "submit",
        "--preset",
        "smoke",
        "--set",
        "num_updates=24",  # killed from update 4: room for a late kill on a loaded machine
        "--set",
        "checkpoint_interval=2",
        "--set",
        "rollout_steps=4",
    )
    store = Store(env["AVNAV_DATABASE_URL"])
    first = worker(env, tmp_path / "first.log")
    assert wait_for(lambda: (c := store.latest_checkpoint(1)) is not None and c.update >= 4)
    first.send_signal(signal.SIGKILL)
    first.wait()
    killed_at = store.get_run(1).update
    assert store.get_run(1).status == "running"  # nobody has noticed yet
    second = worker(env, tmp_path / "second.log", "--exit-when-idle")
    assert second.wait(timeout=600) == 0
    run = store.get_run(1)
    assert run.status == "finished" and run.attempts == 2, run.error
    assert killed_at < 24
    assert "stale heartbeat" in (tmp_path / "second.log").read_text()
    assert_series_complete(store, 1, 24)
    assert [c.update for c in [store.latest_checkpoint(1)]] == [24]
    # Its two attempts' training counted (the first up to its last heartbeat), not the wait for
    # the stale heartbeat (6 s) between them.
    span = (run.finished_at - run.started_at).total_seconds()
    assert 0 < run.trained_seconds < span - 4, (run.trained_seconds, span)


def test_cancel_a_running_run_and_sigterm_requeues(env, tmp_path):
    avnav(
        env,
        "submit",
        "--preset",
        "smoke",
        "--set",
        "num_updates=400",
        "--set",
        "rollout_steps=2",
        "--seeds",
        "2",
    )
    store = Store(env["AVNAV_DATABASE_URL"])
    w = worker(env, tmp_path / "w.log", "--max-parallel", "2")
    assert wait_for(lambda: all(r.update >= 2 for r in store.list_runs()))
    out = avnav(env, "cancel", "1").stdout
    assert "asked to stop" in out
    assert wait_for(lambda: store.get_run(1).status == "cancelled")
    w.send_signal(signal.SIGTERM)
    assert w.wait(timeout=300) == 0
    run = store.get_run(2)
    assert run.status == "queued" and run.worker_id is None and run.update >= 2
    assert store.latest_checkpoint(2).update == run.update  # checkpointed before it let go
    r = avnav(env, "cancel", "99", check=False)
    assert r.returncode == 2 and "run 99 does not exist" in r.stderr


def test_submit_rejects_bad_input_and_queues_nothing(env):
    r = avnav(env, "submit", "--preset", "nope", check=False)
    assert r.returncode == 2 and "preset 'nope' is unknown" in r.stderr
    r = avnav(env, "submit", "--preset", "smoke", "--set", "lr=fast", check=False)
    assert r.returncode == 2 and "lr" in r.stderr
    r = avnav(env, "submit", "--preset", "smoke", "--sweep", "colour=red,blue", check=False)
    assert r.returncode == 2 and "colour" in r.stderr
    r = avnav(env, "submit", "--preset", "smoke", "--sweep", "fusion=concat,nope", check=False)
    assert r.returncode == 2 and "fusion" in r.stderr
    assert Store(env["AVNAV_DATABASE_URL"]).list_runs() == []
    ids = avnav(
        env, "submit", "--preset", "smoke", "--sweep", "fusion=concat,crfn", "--seeds", "2"
    ).stdout.split()
    assert len(ids) == 4
    runs = Store(env["AVNAV_DATABASE_URL"]).list_runs()
    assert sorted((r.fusion, r.seed) for r in runs) == [
        ("concat", 0),
        ("concat", 1),
        ("crfn", 0),
        ("crfn", 1),
    ]
    assert len({r.sweep_id for r in runs}) == 1


def test_a_failed_run_keeps_its_reason_when_closing_its_sinks_fails_too(env, monkeypatch, capfd):
    """The training error is recorded even if the sinks cannot close (an unwritable folder)."""
    import backend.child as child
    from trainer.presets import preset_config
    from trainer.tracking import FanOut

    for key in ("AVNAV_DATABASE_URL", "AVNAV_RUNS", "AVNAV_HEARTBEAT_INTERVAL"):
        monkeypatch.setenv(key, env[key])
    monkeypatch.setenv("AVNAV_WORKER_ID", "w-test")
    store = Store(env["AVNAV_DATABASE_URL"])
    (run_id,) = store.create_runs([preset_config("smoke")])
    assert store.claim("w-test").id == run_id  # as a worker would, before starting the child
    folder = Path(env["AVNAV_RUNS"]) / f"run-{run_id}"
    folder.mkdir(parents=True)
    store.set_paths(run_id, str(folder), str(folder / "recording.rrd"))

    def train(*args, **kwargs):
        raise RuntimeError("the real cause: NaN logits at update 7")

    def close(self):
        raise PermissionError("run folder is read-only")

    monkeypatch.setattr(child, "train", train)
    monkeypatch.setattr(FanOut, "close", close, raising=False)
    assert child.main(run_id) == 1
    run = store.get_run(run_id)
    assert run.status == "failed"
    assert "the real cause: NaN logits at update 7" in run.error
    assert "closing the run's sinks also failed: PermissionError" in run.error
    # ... and its log (the process's output) has the whole traceback.
    err = capfd.readouterr().err
    assert "Traceback" in err and "the real cause: NaN logits at update 7" in err


def test_a_killed_training_process_resumes_from_its_checkpoint(env, tmp_path):
    """SIGKILL of backend.child (as the out-of-memory killer sends) is a lost attempt: the
    same worker re-queues the run, which resumes from its checkpoint and finishes whole."""
    avnav(env, "submit", "--preset", "smoke", "--set", "num_updates=30",
          "--set", "checkpoint_interval=2", "--set", "rollout_steps=4")  # fmt: skip
    store = Store(env["AVNAV_DATABASE_URL"])
    w = worker(env, tmp_path / "worker.log", "--exit-when-idle")
    assert wait_for(lambda: (c := store.latest_checkpoint(1)) is not None and c.update >= 4)
    pids = training_processes(1, env["AVNAV_DATABASE_URL"])
    assert pids, "no training process found"
    for pid in pids:
        os.kill(pid, signal.SIGKILL)
    assert w.wait(timeout=600) == 0
    run = store.get_run(1)
    assert run.status == "finished" and run.attempts == 2, (run.status, run.error)
    assert_series_complete(store, 1, 30)


def test_a_run_killed_on_every_attempt_fails_saying_so(env, tmp_path):
    from backend.executors import ended
    from backend.settings import load_settings
    from backend.worker import MAX_ATTEMPTS, Worker
    from trainer.presets import preset_config

    store = Store(env["AVNAV_DATABASE_URL"])
    (run_id,) = store.create_runs([preset_config("smoke")])
    w = Worker(store, load_settings())
    log = tmp_path / "child.log"
    log.write_text("training...\n")
    # A real-time signal has no name in signal.Signals: named by its number, no crash.
    assert "killed by signal 40" in ended(-40, log).detail and ended(-40, log).lost
    for attempt in range(1, MAX_ATTEMPTS + 1):
        run = store.claim(w.worker_id)
        assert run.id == run_id and run.attempts == attempt
        w._record_outcome(run, ended(-9, log))
        expected = "queued" if attempt < MAX_ATTEMPTS else "failed"
        assert store.get_run(run_id).status == expected
    error = store.get_run(run_id).error
    assert (
        f"exit code -9 (attempt {MAX_ATTEMPTS} of {MAX_ATTEMPTS})" in error and "SIGKILL" in error
    )
