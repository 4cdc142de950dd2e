"""``avnav worker``: claim queued runs and train each in a child process.

The loop: re-queue runs whose heartbeat went stale (their worker died), reap finished
children (a child that crashed without recording an outcome marks its run failed with the end
of its log), and claim runs while fewer than ``max_parallel`` are running. On SIGTERM or Ctrl-C
the children checkpoint and put their runs back in the queue, then the worker exits.
"""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

from .settings import Settings
from .store import Store

PR_SET_PDEATHSIG = 1


def _die_with_parent(sig: int = signal.SIGKILL) -> None:  # in the child, between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, sig)
    except OSError:
        pass


def stop_with_parent() -> None:
    """A process that should wind down (SIGTERM) when the one that started it dies."""
    _die_with_parent(signal.SIGTERM)


@dataclass
class _Child:
    run_id: int
    process: subprocess.Popen
    log: Path


class Worker:
    def __init__(
        self, store: Store, settings: Settings, max_parallel: int = 1, poll_seconds: float = 1.0
    ):
        if max_parallel < 1:
            raise ValueError(f"--max-parallel {max_parallel}: must be at least 1")
        self.store = store
        self.settings = settings
        self.max_parallel = max_parallel
        self.poll_seconds = poll_seconds
        self.worker_id = f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"
        self.children: dict[int, _Child] = {}
        self.stopping = False
        self._last_beat = -float("inf")

    def _start(self, run_id: int) -> None:
        run_dir = (self.settings.runs_dir / f"run-{run_id}").resolve()
        run_dir.mkdir(parents=True, exist_ok=True)
        self.store.set_paths(run_id, str(run_dir), str(run_dir / "recording.rrd"))
        log = run_dir / "worker.log"
        env = {
            **os.environ,
            "AVNAV_WORKER_ID": self.worker_id,
            "AVNAV_DATABASE_URL": self.settings.database_url,
            # Share the cores: N runs with all cores each would thrash (OpenMP spin-waits).
            "AVNAV_TORCH_THREADS": os.environ.get("AVNAV_TORCH_THREADS")
            or str(max(1, (os.cpu_count() or 1) // self.max_parallel)),
        }
        with open(log, "a") as f:
            process = subprocess.Popen(
                [sys.executable, "-m", "backend.child", str(run_id)],
                env=env,
                stdout=f,
                stderr=subprocess.STDOUT,
                preexec_fn=_die_with_parent,
            )
        self.children[run_id] = _Child(run_id, process, log)
        print(f"worker {self.worker_id}: run {run_id} started (log {log})", flush=True)

    def _reap(self) -> None:
        for run_id, child in list(self.children.items()):
            code = child.process.poll()
            if code is None:
                continue
            del self.children[run_id]
            run = self.store.get_run(run_id)
            if run is not None and run.status == "running" and run.worker_id == self.worker_id:
                tail = child.log.read_text()[-4000:] if child.log.exists() else ""
                self.store.finish(run_id, "failed", error=f"exit code {code}\n{tail}")
            status = run.status if run is not None else "gone"
            print(f"worker {self.worker_id}: run {run_id} ended ({status})", flush=True)

    def _heartbeat(self) -> None:
        """Vouch for the live children's runs (a child can take a while to start)."""
        for run_id, child in list(self.children.items()):
            if child.process.poll() is None and not self.store.heartbeat(run_id, self.worker_id):
                # Taken from us (we looked dead to another worker): this attempt must end now.
                child.process.kill()

    def step(self) -> None:
        """One pass of the loop (also used by tests)."""
        now = time.monotonic()
        if now - self._last_beat >= self.settings.heartbeat_interval:
            # One write per heartbeat interval, not per poll: many workers share one database.
            self._last_beat = now
            self.store.worker_alive(self.worker_id, self.max_parallel)
        self._heartbeat()
        for run_id in self.store.requeue_stale(self.settings.heartbeat_timeout):
            print(
                f"worker {self.worker_id}: run {run_id} had a stale heartbeat; re-queued",
                flush=True,
            )
        self._reap()
        while not self.stopping and len(self.children) < self.max_parallel:
            run = self.store.claim(self.worker_id)
            if run is None:
                break
            self._start(run.id)

    def run(self, exit_when_idle: bool = False) -> None:
        def ask_stop(*_):
            self.stopping = True

        signal.signal(signal.SIGTERM, ask_stop)
        signal.signal(signal.SIGINT, ask_stop)
        print(f"worker {self.worker_id}: watching {self.settings.database_url}", flush=True)
        while not self.stopping:
            self.step()
            if exit_when_idle and not self.children and self._nothing_left():
                break
            time.sleep(self.poll_seconds)
        self.shutdown()

    def _nothing_left(self) -> bool:
        """No queued run and no running one: a running run of a dead worker will come back."""
        return not any(self.store.list_runs(status, limit=1) for status in ("queued", "running"))

    def shutdown(self, timeout: float = 120.0) -> None:
        """Ask every child to checkpoint and re-queue its run, then wait for them."""
        for child in self.children.values():
            if child.process.poll() is None:
                child.process.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout
        while self.children and time.monotonic() < deadline:
            self._reap()
            time.sleep(0.2)
        for child in self.children.values():  # did not stop in time
            child.process.kill()
        self._reap()
        self.store.worker_gone(self.worker_id)
