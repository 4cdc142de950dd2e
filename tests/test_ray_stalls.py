"""The stall watch under Ray (issue 44): a Ray task's training process that stops moving is
asked to stop, then killed by a forced ray.cancel, and its run re-queued. Its own file, so that
pytest-xdist runs it beside test_ray.py's long test instead of after it."""

import signal
import time
from pathlib import Path

from test_ray import child_pid, ray_env  # noqa: F401 (ray_env: a fixture)
from test_stalls import _stop_outside_a_write
from test_worker import avnav, wait_for, worker

from backend.ray_executor import STOP_SECONDS
from backend.store import Store


def gone(pid: int) -> bool:
    """The process has exited: no longer in /proc, or a zombie its new parent has not reaped."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except (FileNotFoundError, ProcessLookupError):
        return True


def test_a_stalled_ray_task_is_stopped_then_killed_and_its_run_requeued(ray_env, tmp_path):  # noqa: F811
    """The stall watch under Ray (issue 44): a training process stopped (SIGSTOP) past
    AVNAV_STALL_KILL_S is asked to stop (ray.cancel: it cannot), then killed (ray.cancel with
    force: its Ray worker dies and takes the child with it), well before the task's own
    STOP_SECONDS; the run goes back to the queue and trains again from its checkpoint."""
    env, address = ray_env
    # 30 s also to start (a Ray worker, torch, the scenes) on a loaded machine; still far below
    # the task's own STOP_SECONDS, which a kill that did not work would wait out.
    env = env | {"AVNAV_STALL_FACTOR": "3", "AVNAV_STALL_FLOOR_S": "2",
                 "AVNAV_STALL_KILL_S": "30"}  # fmt: skip
    store = Store(env["AVNAV_DATABASE_URL"])
    long_run = ["--preset", "smoke", "--set", "num_updates=2000", "--set", "rollout_steps=2"]
    assert avnav(env, "submit", *long_run).stdout.split() == ["1"]
    log = tmp_path / "worker.log"
    w = worker(env, log, "--executor", "ray", "--ray-address", address)
    try:
        assert wait_for(lambda: (c := store.latest_checkpoint(1)) is not None and c.update >= 2,
                        timeout=180), log.read_text()[-3000:]  # fmt: skip
        pid = child_pid(1, env["AVNAV_DATABASE_URL"])
        attempts = store.get_run(1).attempts
        _stop_outside_a_write(pid, tmp_path / "experiments.db")
        stopped = time.monotonic()
        assert wait_for(lambda: store.get_run(1).attempts == attempts + 1, timeout=240), (
            log.read_text()
        )
        # A working kill takes ~30 s and a few; one Ray ignored would wait 120 s more.
        assert time.monotonic() - stopped < 30 + STOP_SECONDS / 2
        assert wait_for(lambda: gone(pid), timeout=10)
        text = log.read_text()
        assert "asked to checkpoint and stop" in text and "killed; back to the queue" in text
        resumed_from = store.latest_checkpoint(1).update
        assert wait_for(lambda: store.latest_checkpoint(1).update > resumed_from, timeout=180)
        assert child_pid(1, env["AVNAV_DATABASE_URL"]) not in (None, pid)
        updates = [u for u, _, _ in store.series(1, "perf/fps")]
        assert updates == list(range(1, len(updates) + 1))  # no gap, no duplicate
    finally:
        w.send_signal(signal.SIGTERM)
        assert w.wait(timeout=180) == 0, log.read_text()[-3000:]
    assert store.get_run(1).status == "queued"
