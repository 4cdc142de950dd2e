"""`avnav up` watches its worker: a killed worker is restarted and its run resumes."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
from test_dashboard import free_port, wait_healthy
from test_worker import assert_series_complete, wait_for

from backend.store import Store
from trainer.presets import preset_config

ROOT = Path(__file__).resolve().parents[1]


def start_up(tmp_path: Path, url: str, **env_extra: str):
    """``avnav up`` (no viewer, no token) on ``url``; (process, base URL, log path)."""
    port = free_port()
    env = {**os.environ, "AVNAV_DATABASE_URL": url, "AVNAV_RUNS": str(tmp_path / "runs"),
           "AVNAV_VIEWER_PORT": "off", **env_extra}  # fmt: skip
    env.pop("AVNAV_TOKEN", None)
    log = tmp_path / "up.log"
    up = subprocess.Popen(
        [sys.executable, "-m", "backend", "up", "--port", str(port)],
        cwd=ROOT, env=env, stdout=open(log, "w"), stderr=subprocess.STDOUT,
    )  # fmt: skip
    return up, f"http://127.0.0.1:{port}", log


def test_a_killed_worker_is_restarted_and_its_run_resumes_without_gaps(tmp_path):
    url = f"sqlite:///{tmp_path / 'experiments.db'}"
    store = Store(url)
    # Killed from update 4 of 30: room for a late kill on a loaded machine.
    config = preset_config("smoke", num_updates=30, checkpoint_interval=2, rollout_steps=4)
    (run_id,) = store.create_runs([config])
    up, base, log = start_up(tmp_path, url, AVNAV_HEARTBEAT_INTERVAL="1",
                             AVNAV_HEARTBEAT_TIMEOUT="120", AVNAV_TORCH_THREADS="1")  # fmt: skip
    try:
        wait_healthy(base, log=log)
        assert wait_for(
            lambda: (c := store.latest_checkpoint(run_id)) is not None and c.update >= 4
        )
        first = httpx.get(f"{base}/api/health").json()["local_worker"]
        assert first["state"] == "running" and first["restarts"] == 0
        os.kill(first["pid"], signal.SIGKILL)
        killed = time.monotonic()
        # Re-queued at once (not after the 120 s heartbeat timeout) and resumed by a new worker.
        assert wait_for(lambda: store.get_run(run_id).status == "finished", timeout=300), (
            log.read_text()
        )
        assert time.monotonic() - killed < 120
        health = httpx.get(f"{base}/api/health").json()["local_worker"]
        assert health["restarts"] == 1 and health["pid"] != first["pid"]
        # The supervisor sampled the worker's memory while it lived: a SIGKILL says it.
        assert health["last_exit"]["how"].startswith("killed by SIGKILL (out of memory? RSS was ")
        assert health["last_exit"]["requeued"] == [run_id]
        run = store.get_run(run_id)
        assert run.attempts == 2, run.error
        assert_series_complete(store, run_id, 30)
    finally:
        up.send_signal(signal.SIGTERM)
        up.wait(timeout=200)
    assert "worker restarted" in log.read_text()


def test_stopping_with_open_streams_ends_them_cleanly(tmp_path):
    """A dashboard tab keeps two streams open; SIGTERM ends them and the server stops without
    'Exception in ASGI application' (it used to wait for the graceful timeout, then fail)."""
    import threading

    up, base, log = start_up(tmp_path, f"sqlite:///{tmp_path / 'e.db'}")
    ended = []

    def listen() -> None:
        with httpx.stream("GET", f"{base}/api/events", timeout=60) as r:
            for _ in r.iter_lines():
                pass
        ended.append(True)

    wait_healthy(base, log=log)
    streams = [threading.Thread(target=listen, daemon=True) for _ in range(2)]
    for t in streams:
        t.start()
    time.sleep(1.5)
    up.send_signal(signal.SIGTERM)
    assert up.wait(timeout=30) in (0, 143, -signal.SIGTERM)
    for t in streams:
        t.join(timeout=10)
    assert ended == [True, True]  # both streams were ended by the server, not cut
    text = log.read_text()
    assert "Exception in ASGI application" not in text and "AVNav Lab stopped" in text, text


def test_the_supervisor_restarts_even_when_the_database_fails(capsys):
    from backend.executors import describe_exit
    from backend.supervisor import WorkerSupervisor

    class Down:
        def requeue_worker(self, prefix):
            raise OSError("database is locked")

    supervisor = WorkerSupervisor(Down(), max_parallel=1)
    supervisor.process = subprocess.Popen(["true"])
    supervisor.process.wait()
    supervisor._died(-9, supervisor.process.pid)
    state = supervisor.state()
    assert state["state"] == "restarting"
    assert state["last_exit"]["how"] == "killed by SIGKILL (out of memory? no RSS was sampled)"
    assert state["last_exit"]["requeued"] == [] and "could not re-queue" in capsys.readouterr().out
    assert describe_exit(-99) == "killed by signal 99" and describe_exit(3) == "exit code 3"
