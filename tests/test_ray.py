"""`avnav worker --executor ray` against a local Ray head with 2 CPUs.

Runs train as Ray tasks that reserve their RunConfig's CPUs; the database stays the source of
truth for status, metrics and cancels.
"""

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from datetime import UTC
from pathlib import Path

import pytest
from conftest import training_processes
from test_dashboard import free_port
from test_worker import assert_series_complete, avnav, wait_for, worker

from backend.store import Store

RAY = Path(sys.executable).with_name("ray")


@pytest.fixture
def ray_env(tmp_path):
    """A Ray head (2 CPUs) on a free port, and the environment a worker needs to join it."""
    port = free_port()
    # Ray's unix sockets live under the temp dir: pytest's tmp_path can exceed their 107 bytes.
    temp = tempfile.mkdtemp(prefix="ray", dir="/tmp")
    env = {
        **os.environ,
        "AVNAV_DATABASE_URL": f"sqlite:///{tmp_path / 'experiments.db'}",
        "AVNAV_RUNS": str(tmp_path / "runs"),
        "AVNAV_HEARTBEAT_INTERVAL": "1",
        "AVNAV_HEARTBEAT_TIMEOUT": "6",
        # Ray 2.61 asks every client for the cluster's token.
        "RAY_AUTH_TOKEN": secrets.token_hex(16),
    }
    env.pop("RAY_ADDRESS", None)
    head = subprocess.Popen(
        [
            str(RAY), "start", "--head", "--block", "--num-cpus", "2", "--port", str(port),
            "--include-dashboard=false",
            "--disable-usage-stats", "--object-store-memory", str(200 * 2**20), "--temp-dir", temp,
        ],
        env=env, stdout=open(tmp_path / "ray-head.log", "w"), stderr=subprocess.STDOUT,
    )  # fmt: skip

    def listening():
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return True
        except OSError:
            return head.poll() is not None  # died: stop waiting, the assert says why

    assert wait_for(listening, timeout=60) and head.poll() is None, (
        tmp_path / "ray-head.log"
    ).read_text()[-3000:]
    yield env, f"127.0.0.1:{port}"
    head.send_signal(signal.SIGTERM)  # --block: the head takes its raylet and workers with it
    try:
        head.wait(timeout=60)
    except subprocess.TimeoutExpired:
        head.kill()
    shutil.rmtree(temp, ignore_errors=True)


def test_ray_executor_trains_in_parallel_cancels_and_requeues(ray_env, tmp_path):
    env, address = ray_env
    store = Store(env["AVNAV_DATABASE_URL"])
    long_run = ["--preset", "smoke", "--set", "num_updates=400", "--set", "rollout_steps=2"]
    # Smoke runs, a little longer than 3 updates so that their overlap is easy to see.
    two = ["--preset", "smoke", "--set", "num_updates=6", "--seeds", "2"]
    assert avnav(env, "submit", *two).stdout.split() == ["1", "2"]
    log = tmp_path / "worker.log"
    w = worker(env, log, "--executor", "ray", "--ray-address", address, "--max-parallel", "3")
    try:
        check_ray_worker(env, store, log, w, long_run)
    finally:
        if w.poll() is None:
            w.kill()


def child_pid(run_id: int, database_url: str) -> int | None:
    """The process training the run (``python -m backend.child RUN_ID``) of this database."""
    found = training_processes(run_id, database_url)
    return found[0] if found else None


def parent_pid(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])


def training_window(store: Store, run_id: int) -> tuple[float, float]:
    """From the run's first logged update (its wall time) to its end: while it was training."""
    from sqlalchemy import func, select

    from backend.models import MetricPoint

    with store.read() as s:
        first = s.scalar(
            select(func.min(MetricPoint.wall_time)).where(
                MetricPoint.run_id == run_id, MetricPoint.key == "perf/fps"
            )
        )
    end = store.get_run(run_id).finished_at.replace(tzinfo=UTC).timestamp()
    return first, end


def check_ray_worker(env, store, log, w, long_run):

    # Two smoke runs train at the same time on the 2 CPUs and finish with their metrics.
    finished = wait_for(lambda: {r.status for r in store.list_runs()} == {"finished"}, timeout=360)
    assert finished, log.read_text()[-3000:]
    (start_1, end_1), (start_2, end_2) = (training_window(store, i) for i in (1, 2))
    # Read from what the runs logged, not polled: on a loaded machine a poll can miss the
    # moment both are training when the smoke runs are short.
    assert max(start_1, start_2) < min(end_1, end_2), "runs 1 and 2 did not train at once"
    for run_id in (1, 2):
        assert store.get_run(run_id).error is None
        assert_series_complete(store, run_id, 6)
        assert [e.kind for e in store.episodes(run_id)].count("eval") > 0
    assert " on ray" in log.read_text()

    # A third, long run is cancelled while it trains: it stops far short of its 400 updates.
    assert avnav(env, "submit", *long_run).stdout.split() == ["3"]
    assert wait_for(lambda: store.get_run(3).update >= 2, timeout=120)
    # A run asking for both CPUs waits in Ray's queue (run 3 holds one): cancelled unstarted.
    assert avnav(env, "submit", *long_run, "--set", "cpus=2").stdout.split() == ["4"]
    assert wait_for(lambda: store.get_run(4).status == "running", timeout=30)
    time.sleep(3)
    assert store.get_run(4).update == 0 and store.series(4, "perf/fps") == []
    assert "asked to stop" in avnav(env, "cancel", "4").stdout
    assert wait_for(lambda: store.get_run(4).status == "cancelled", timeout=30)
    assert "asked to stop" in avnav(env, "cancel", "3").stdout
    assert wait_for(lambda: store.get_run(3).status == "cancelled", timeout=60)
    stopped_at = store.get_run(3).update
    assert 2 <= stopped_at < 400
    assert wait_for(lambda: "run 3 ended (cancelled)" in log.read_text(), timeout=30)
    time.sleep(2)
    assert store.get_run(3).update == stopped_at  # its task is gone, not training on

    # A run no node of the cluster could take fails at once, saying why.
    assert avnav(env, "submit", "--preset", "smoke", "--set", "gpus=1").stdout.split() == ["5"]
    assert wait_for(lambda: store.get_run(5).status == "failed", timeout=30)
    assert "asks for 1 GPU (RunConfig gpus) but no node" in store.get_run(5).error

    # The Ray worker process under a run dies: the run is re-queued, claimed again and resumes.
    assert avnav(env, "submit", *long_run).stdout.split() == ["6"]
    assert wait_for(lambda: (c := store.latest_checkpoint(6)) is not None and c.update >= 2)
    os.kill(parent_pid(child_pid(6, env["AVNAV_DATABASE_URL"])), signal.SIGKILL)
    assert wait_for(lambda: store.get_run(6).attempts == 2, timeout=60), log.read_text()[-2000:]
    resumed_from = store.latest_checkpoint(6).update
    assert wait_for(lambda: store.latest_checkpoint(6).update > resumed_from, timeout=120)
    updates = [u for u, _, _ in store.series(6, "perf/fps")]
    assert updates == list(range(1, len(updates) + 1))  # no gap, no duplicate across attempts

    # SIGTERM: the worker's Ray tasks checkpoint and put their runs back in the queue.
    w.send_signal(signal.SIGTERM)
    assert w.wait(timeout=180) == 0, log.read_text()[-3000:]
    run = store.get_run(6)
    assert run.status == "queued" and run.worker_id is None, run.error
    assert store.latest_checkpoint(6).update == run.update


def test_ray_executor_says_what_is_wrong(tmp_path):
    env = {**os.environ, "AVNAV_DATABASE_URL": f"sqlite:///{tmp_path / 'e.db'}"}
    r = avnav(env, "worker", "--executor", "ray", "--ray-address", f"127.0.0.1:{free_port()}",
              check=False)  # fmt: skip
    assert r.returncode == 2 and "no Ray head answers at 127.0.0.1:" in r.stderr
    r = avnav(env, "worker", "--ray-address", "127.0.0.1:6379", check=False)
    assert r.returncode == 2 and "--ray-address is only for --executor ray" in r.stderr
