"""The worker that ``avnav up`` runs beside the API, watched: restarted when it dies.

Left alone, a killed worker stayed a zombie, its runs showed ``running`` until the heartbeat
timeout and ``/api/health`` listed no worker. The supervisor polls the worker process; when it
exits without being asked to, the runs it held are put back in the queue at once (its children
died with it: they end with their parent) and a new worker is started after a back-off that
doubles from 1 s to 60 s and resets once a worker has lived a minute. ``state()`` is what
``/api/health`` shows under ``local_worker``.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from datetime import UTC, datetime

from .executors import describe_end, rss_mb
from .store import Store
from .worker import stop_with_parent, worker_id_prefix

FIRST_BACKOFF_S = 1.0
MAX_BACKOFF_S = 60.0
HEALTHY_AFTER_S = 60.0  # a worker that lived this long resets the back-off
STOP_TIMEOUT_S = 180.0


class WorkerSupervisor:
    def __init__(self, store: Store, max_parallel: int, poll_s: float = 0.5):
        self.store = store
        self.max_parallel = max_parallel
        self.poll_s = poll_s
        self.process: subprocess.Popen | None = None
        self.restarts = 0
        self.last_exit: dict | None = None
        self._started_at = 0.0
        self._backoff = FIRST_BACKOFF_S
        self._restart_at: float | None = None
        self._rss_mb: float | None = None  # the worker's, as last sampled: said if it is killed
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._watch, name="worker-supervisor", daemon=True)

    def start(self) -> None:
        self._spawn()
        self._thread.start()

    def _spawn(self) -> None:
        self.process = subprocess.Popen(
            [sys.executable, "-m", "backend", "worker", "--max-parallel", str(self.max_parallel)],
            preexec_fn=stop_with_parent,  # even if `avnav up` is killed outright
        )
        self._started_at = time.monotonic()

    def _watch(self) -> None:
        while not self._stop.wait(self.poll_s):
            with self._lock:
                if self._stop.is_set():
                    return
                if self._restart_at is not None:
                    if time.monotonic() >= self._restart_at:
                        self._restart_at = None
                        self.restarts += 1
                        self._spawn()
                        print(f"avnav up: worker restarted (pid {self.process.pid})", flush=True)
                    continue
                code, pid = self.process.poll(), self.process.pid
            if code is None:
                self._rss_mb = rss_mb(pid) or self._rss_mb
            else:
                self._died(code, pid)  # outside the lock: /api/health must not wait on it

    def _died(self, code: int, pid: int) -> None:
        """Re-queue the dead worker's runs (a database write, which may be slow or fail:
        the database may be why it died), then schedule the restart."""
        try:
            requeued = self.store.requeue_worker(worker_id_prefix(pid))
        except Exception as exc:  # the database may be why it died: restart anyway
            requeued = []
            print(f"avnav up: could not re-queue the dead worker's runs ({exc}); the next "
                  "worker re-queues them after the heartbeat timeout", flush=True)  # fmt: skip
        how = describe_end(code, self._rss_mb)  # "killed by SIGKILL (out of memory? RSS ...)"
        self._rss_mb = None
        with self._lock:
            if time.monotonic() - self._started_at >= HEALTHY_AFTER_S:
                self._backoff = FIRST_BACKOFF_S
            self.last_exit = {
                "code": code,
                "how": how,
                "at": datetime.now(UTC).isoformat(),
                "requeued": requeued,
            }
            print(
                f"avnav up: the worker died ({how}); runs {requeued or 'none'} back in the "
                f"queue; restarting in {self._backoff:.0f} s",
                flush=True,
            )
            self._restart_at = time.monotonic() + self._backoff
            self._backoff = min(MAX_BACKOFF_S, 2 * self._backoff)

    def state(self) -> dict:
        """For /api/health: running / restarting / stopped, restarts so far, the last death."""
        with self._lock:
            if self._stop.is_set():
                state = "stopped"
            elif self._restart_at is not None:
                state = "restarting"
            else:
                state = "running" if self.process and self.process.poll() is None else "starting"
            return {
                "state": state,
                "pid": self.process.pid if self.process else None,
                "restarts": self.restarts,
                "last_exit": self.last_exit,
            }

    def stop(self) -> None:
        """Tell the worker to stop (it checkpoints its runs and re-queues them) and wait."""
        with self._lock:
            self._stop.set()
        process = self.process
        if process is None or process.poll() is not None:
            return
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
