"""Stalled runs (issue 44): a training process that stops moving (SIGSTOP) is marked stalled by
its worker, in the run's log, the run list and /api/health, and cleared when it moves again; one
stalled past AVNAV_STALL_KILL_S is killed, not waited on, and re-queued; each stall is one
webhook."""

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

from conftest import training_processes
from test_notify import Hooks

from backend.stalls import CLEAR, KILL, MARK, STOP, StallPolicy, StallWatch
from backend.store import Store

ROOT = Path(__file__).resolve().parents[1]


def test_the_watch_marks_clears_stops_and_kills():
    policy = StallPolicy(factor=10, floor_s=60, kill_s=600)
    # 10 update times of 5 s each (80 frames at 16 frames/s): 50 s, below the floor.
    assert policy.limit(16.0, 80, "training") == 60
    assert policy.limit(1.0, 80, "training") == 800  # a slow run gets longer
    assert policy.limit(1.0, 80, "evaluating val: 3 of 50 episodes") == 60
    assert policy.limit(None, 80, "training") == 60  # no update measured yet
    assert policy.limit(16.0, 80, "building scenes", trained=False) == 600  # starting
    w = StallWatch(policy, now=0.0)
    assert w.observe(0, "starting", None, 80, now=0.0) is None
    assert w.observe(0, "starting", None, 80, now=599.0) is None  # a slow start is no stall
    assert w.observe(1, "training", 16.0, 80, now=601.0) is None
    w = StallWatch(policy, now=0.0)
    assert w.observe(1, "training", 16.0, 80, now=1.0) is None
    assert w.observe(1, "training", 16.0, 80, now=60.0) is None  # 59 s quiet
    assert w.observe(1, "training", 16.0, 80, now=61.5) == MARK
    w.stalled = True  # the database took the mark
    assert w.observe(1, "training", 16.0, 80, now=100.0) is None
    assert w.observe(2, "training", 16.0, 80, now=101.0) == CLEAR  # it moved
    w.stalled = False
    assert w.observe(2, "evaluating", 16.0, 80, now=150.0) is None  # a phase is a move too
    # Not seen quiet until past the kill limit: marked first, stopped at the next look.
    assert w.observe(2, "evaluating", 16.0, 80, now=150.0 + 600) == MARK
    w.stalled = True
    assert w.observe(2, "evaluating", 16.0, 80, now=150.0 + 600) == STOP
    assert w.observe(2, "evaluating", 16.0, 80, now=150.0 + 630) is None  # its limit to stop
    assert w.observe(2, "evaluating", 16.0, 80, now=150.0 + 660) == KILL


def _stop_outside_a_write(pid: int, db: Path) -> None:
    """SIGSTOP the training process, but not while it holds SQLite's write lock (a process
    stopped inside a transaction blocks every writer; the worker kills it anyway, but this
    test is about the marks, which are writes)."""
    for _ in range(100):
        os.kill(pid, signal.SIGSTOP)
        try:
            conn = sqlite3.connect(db, timeout=0.5)
            conn.execute("BEGIN IMMEDIATE")
            conn.rollback()
            conn.close()
            return
        except sqlite3.OperationalError:
            os.kill(pid, signal.SIGCONT)
            time.sleep(0.05)
    raise AssertionError("the training process always held the write lock")


def wait_for(predicate, timeout=300.0, every=0.2):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return True
        time.sleep(every)
    return False


def test_a_stopped_run_is_stalled_cleared_then_killed_and_requeued(tmp_path, client):
    hooks = Hooks()
    db = tmp_path / "experiments.db"  # the client's (conftest.settings)
    env = {
        **os.environ,
        "AVNAV_HEARTBEAT_INTERVAL": "0.5",
        "AVNAV_TORCH_THREADS": "1",
        "AVNAV_STALL_FACTOR": "3",
        "AVNAV_STALL_FLOOR_S": "2",
        # Also what a run gets to start (torch, its scenes): a loaded machine takes a while.
        "AVNAV_STALL_KILL_S": "20",
        "AVNAV_NOTIFY": hooks.url,
    }
    subprocess.run([sys.executable, "-m", "backend", "submit", "--preset", "smoke", "--set",
                    "num_updates=2000", "--set", "rollout_steps=2"], cwd=ROOT, env=env,
                   check=True, capture_output=True)  # fmt: skip
    store = Store(env["AVNAV_DATABASE_URL"])
    log = open(tmp_path / "worker.log", "w")
    worker = subprocess.Popen([sys.executable, "-m", "backend", "worker"], cwd=ROOT, env=env,
                              stdout=log, stderr=subprocess.STDOUT)  # fmt: skip
    try:
        assert wait_for(lambda: (r := store.get_run(1)).update >= 2 and r.phase == "training")
        (pid,) = training_processes(1, env["AVNAV_DATABASE_URL"])
        _stop_outside_a_write(pid, db)
        stopped_at = store.get_run(1).update
        assert wait_for(lambda: store.get_run(1).stalled_at is not None, timeout=60)
        run = store.get_run(1)
        assert run.status == "running" and run.update == stopped_at
        run_log = Path(run.run_dir) / "worker.log"
        assert "stalled: no progress for" in run_log.read_text()
        # The API says so: the run, the run list, and /api/health.
        health = client.get("/api/health").json()
        assert [(s["id"], s["update"]) for s in health["stalled"]] == [(1, stopped_at)]
        assert health["stalled"][0]["quiet_seconds"] >= 2
        assert client.get("/api/runs/1").json()["stalled_at"] is not None
        assert client.get("/api/runs").json()["items"][0]["stalled_at"] is not None
        os.kill(pid, signal.SIGCONT)  # it moves again: the mark clears by itself
        assert wait_for(lambda: store.get_run(1).stalled_at is None, timeout=60)
        assert client.get("/api/health").json()["stalled"] == []
        assert store.get_run(1).update > stopped_at
        assert "moving again" in run_log.read_text()
        # Stopped again, past AVNAV_STALL_KILL_S: asked to stop (it cannot), killed, re-queued,
        # and the same worker takes it again from its checkpoint.
        attempts = store.get_run(1).attempts
        _stop_outside_a_write(pid, db)
        assert wait_for(lambda: store.get_run(1).attempts == attempts + 1, timeout=180)
        assert wait_for(lambda: not Path(f"/proc/{pid}").exists(), timeout=10)
        text = run_log.read_text()
        assert "asked to checkpoint and stop" in text and "killed" in text
        assert wait_for(lambda: training_processes(1, env["AVNAV_DATABASE_URL"]) != [])
        assert training_processes(1, env["AVNAV_DATABASE_URL"]) != [pid]
        # One webhook for each stall (each mark in the log), none for the clear.
        marks = run_log.read_text().count("stalled: no progress for")
        assert wait_for(lambda: len(hooks.bodies) >= marks, timeout=30)
        time.sleep(1.5)  # a second delivery of one would come within a notifier's poll
        assert [(b["run_id"], b["event"]) for b in hooks.bodies] == [(1, "stalled")] * marks
        assert any(f"stalled at update {stopped_at}" in b["text"] for b in hooks.bodies)
    finally:
        worker.send_signal(signal.SIGTERM)
        worker.wait(timeout=300)
        hooks.close()
    assert store.get_run(1).status == "queued"  # the worker let it go with a checkpoint
