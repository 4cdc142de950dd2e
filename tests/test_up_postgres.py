"""`avnav up` and two more workers on a real PostgreSQL server run a 4-run sweep to the end."""

import os
import subprocess
import sys
import time

import httpx
from test_dashboard import free_port, wait_healthy
from test_worker import ROOT

from backend.store import Store


def test_up_and_two_workers_finish_a_sweep_on_postgres(postgres_server, tmp_path):
    url = postgres_server.create_database("up_sweep")
    port = free_port()
    env = {
        **os.environ,
        "AVNAV_DATABASE_URL": url,
        "AVNAV_RUNS": str(tmp_path / "runs"),
        "AVNAV_VIEWER_PORT": "off",
        "AVNAV_HEARTBEAT_INTERVAL": "1",
        "AVNAV_TORCH_THREADS": "1",
    }
    env.pop("AVNAV_TOKEN", None)
    logs = [open(tmp_path / f"{name}.log", "w") for name in ("up", "w1", "w2")]
    up = subprocess.Popen(
        [sys.executable, "-m", "backend", "up", "--port", str(port)],
        cwd=ROOT, env=env, stdout=logs[0], stderr=subprocess.STDOUT,
    )  # fmt: skip
    workers = [
        subprocess.Popen(
            [sys.executable, "-m", "backend", "worker"],
            cwd=ROOT,
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
        )  # fmt: skip
        for log in logs[1:]
    ]
    base = f"http://127.0.0.1:{port}"
    try:
        wait_healthy(base, log=tmp_path / "up.log")
        body = {"preset": "smoke", "grid": {"fusion": ["concat", "crfn"]}, "seeds": 2}
        r = httpx.post(f"{base}/api/sweeps", json=body)
        assert r.status_code == 200 and r.json()["count"] == 4
        ids = r.json()["ids"]
        deadline = time.time() + 900
        while time.time() < deadline:
            runs = httpx.get(f"{base}/api/runs", params={"sweep_id": r.json()["sweep_id"]}).json()
            if all(run["status"] == "finished" for run in runs["items"]):
                break
            assert not any(run["status"] == "failed" for run in runs["items"]), runs
            time.sleep(1)
        store = Store(url)
        finished = [store.get_run(i) for i in ids]
        assert [run.status for run in finished] == ["finished"] * 4
        assert [run.attempts for run in finished] == [1] * 4
        for run in finished:  # every update's points are in the shared database
            assert [u for u, _, _ in store.series(run.id, "train/return")] == [1, 2, 3]
        health = httpx.get(f"{base}/api/health").json()
        assert len(health["workers"]) == 3  # the one of `avnav up` and the two others
        (up_worker,) = {w.pid for w in store.active_workers(60)} - {p.pid for p in workers}
    finally:
        for p in (*workers, up):
            p.terminate()
        for p in (*workers, up):
            p.wait(timeout=200)
    # SIGTERM to `avnav up` stops its own worker too (none is left behind).
    deadline = time.time() + 30
    while time.time() < deadline and alive(up_worker):
        time.sleep(0.2)
    assert not alive(up_worker)


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return not open(f"/proc/{pid}/stat").read().split(") ")[1].startswith("Z")
