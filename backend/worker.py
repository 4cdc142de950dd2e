"""``avnav worker``: claim queued runs and train each in a child process (``executors``).

The loop: re-queue runs whose heartbeat went stale (their worker died), reap finished
children (a child that crashed without recording an outcome marks its run failed with the end
of its log), and claim runs while fewer than ``max_parallel`` are running. On SIGTERM or Ctrl-C
the children checkpoint and put their runs back in the queue, then the worker exits. The
children run here (``LocalExecutor``) or as Ray tasks on a cluster (``ray_executor``).
"""

from __future__ import annotations

import os
import signal
import socket
import time
import uuid
from dataclasses import dataclass, field
from datetime import timedelta
from pathlib import Path

from trainer.config import make_config

from . import ingest
from .db import StoreError, absolute_url
from .executors import Ended, Executor, Job, LocalExecutor, stop_with_parent
from .models import utcnow
from .notify import Notifier
from .settings import Settings
from .stalls import CLEAR, KILL, MARK, STOP, StallPolicy, StallWatch
from .store import Store

__all__ = ["Worker", "stop_with_parent"]

MAX_ATTEMPTS = 3  # a run whose machine keeps dying under it (e.g. out of memory) then fails
# What a run's training processes write, in its run folder (served as GET /api/runs/{id}/log).
LOG_FILE = "worker.log"


@dataclass
class _Claim:
    """A claimed run: its job, and the owner id this claim writes as (one per claim, so a
    lingering earlier attempt of the same run cannot pass for this one)."""

    job: Job
    owner: str
    log: Path
    watch: StallWatch
    stalled: str | None = None  # why it was killed, once it was (a stall past the limit)
    said: set = field(default_factory=set)


def worker_id_prefix(pid: int) -> str:
    """What every owner id of the worker process ``pid`` on this machine starts with (the
    supervisor re-queues a dead worker's runs by it)."""
    return f"{socket.gethostname()}:{pid}:"


class Worker:
    def __init__(
        self,
        store: Store,
        settings: Settings,
        max_parallel: int | None = 1,
        poll_seconds: float = 1.0,
        executor: Executor | None = None,
    ):
        if max_parallel is not None and max_parallel < 1:
            raise ValueError(f"--max-parallel {max_parallel}: must be at least 1")
        self.store = store
        self.settings = settings
        self._born = time.monotonic()
        self.executor = executor or LocalExecutor(max_parallel or 1)
        self.max_parallel = max_parallel  # None: as many as the executor has room for
        self.poll_seconds = poll_seconds
        self.worker_id = worker_id_prefix(os.getpid()) + uuid.uuid4().hex[:6]
        self.children: dict[int, _Claim] = {}
        self.stopping = False
        self._last_beat = -float("inf")
        self._claims = 0
        self._store_error: str | None = None  # the last one said, so a long outage says it once
        self.stall_policy = StallPolicy(
            settings.stall_factor, settings.stall_floor_s, settings.stall_kill_s
        )
        # Delivers the database's events to AVNAV_NOTIFY from a thread of its own: a webhook
        # that is down or slow never holds up this loop (or the training processes).
        self.notifier = (
            Notifier(store, settings.notify, settings.public_url, self.worker_id)
            if settings.notify
            else None
        )

    def capacity(self) -> int:
        return self.max_parallel or self.executor.capacity()

    def _child_env(self, owner: str) -> dict[str, str]:
        """What a run's process needs to find its run, wherever it is started."""
        return {
            **{k: v for k, v in os.environ.items() if k.startswith("AVNAV_")},
            "AVNAV_WORKER_ID": owner,
            "AVNAV_DATABASE_URL": absolute_url(self.settings.database_url),
            "AVNAV_RUNS": str(self.settings.runs_dir.resolve()),
            "AVNAV_HEARTBEAT_INTERVAL": str(self.settings.heartbeat_interval),
            "AVNAV_HEARTBEAT_TIMEOUT": str(self.settings.heartbeat_timeout),
        }

    def _start(self, run, owner: str) -> None:
        run_dir = (self.settings.runs_dir / f"run-{run.id}").resolve()
        run_dir.mkdir(parents=True, exist_ok=True)
        self.store.set_paths(run.id, str(run_dir), str(run_dir / "recording.rrd"))
        log = run_dir / LOG_FILE
        env = self._child_env(owner)
        try:
            job = self.executor.start(run.id, make_config(run.config), env, log)
        except ValueError as exc:  # the executor can never run it (e.g. more GPUs than exist)
            self.store.finish(run.id, "failed", error=str(exc))
            print(f"worker {self.worker_id}: run {run.id} failed: {exc}", flush=True)
            return
        self.children[run.id] = _Claim(
            job, owner, log, StallWatch(self.stall_policy, time.monotonic())
        )
        print(f"worker {self.worker_id}: run {run.id} started (log {log})", flush=True)

    def _reap(self) -> None:
        for run_id, claim in list(self.children.items()):
            ended = claim.job.poll()
            if ended is None:
                continue
            run = self.store.get_run(run_id)
            if run is not None and run.status == "running" and run.worker_id == claim.owner:
                self._record_outcome(run, ended)  # it ended without recording one
                run = self.store.get_run(run_id)
                if ended.lost and run is not None:
                    self._say_lost(run, ended)
            # Only once its outcome is in: a database that cannot be written keeps the claim
            # for the next pass, instead of leaving the run "running" for good.
            del self.children[run_id]
            status = run.status if run is not None else "gone"
            print(f"worker {self.worker_id}: run {run_id} ended ({status})", flush=True)

    def _say_lost(self, run, ended: Ended) -> None:
        """A killed training process (out of memory?) in the worker's log and the run's own, so
        the run's log says why it started again, not only its next attempt's output."""
        what = (ended.detail.splitlines() or ["its training process was lost"])[0]
        line = f"run {run.id}: {what}; it is {run.status} now"
        print(f"worker {self.worker_id}: {line}", flush=True)
        if run.run_dir:
            try:
                with open(os.path.join(run.run_dir, LOG_FILE), "a") as f:
                    f.write(f"avnav worker: {line}\n")
            except OSError:
                pass  # the run folder may be gone or full: the worker's log has it

    def _record_outcome(self, run, ended: Ended) -> None:
        """For a job that crashed, never started, or lost its machine."""
        claim = self.children.get(run.id)
        stalled = claim.stalled if claim is not None else None
        if run.cancel_requested:
            self.store.finish(run.id, "cancelled")
        elif stalled and run.attempts < MAX_ATTEMPTS:
            self.store.finish(run.id, "queued")  # resumes from its last checkpoint
        elif stalled:
            self.store.finish(
                run.id, "failed", error=f"{stalled} (attempt {run.attempts} of {MAX_ATTEMPTS})"
            )
        elif self.stopping or (ended.lost and run.attempts < MAX_ATTEMPTS):
            self.store.finish(run.id, "queued")  # resumes from its last checkpoint
        else:
            code = "no exit code" if ended.code is None else f"exit code {ended.code}"
            tries = f" (attempt {run.attempts} of {MAX_ATTEMPTS})" if ended.lost else ""
            self.store.finish(run.id, "failed", error=f"{code}{tries}\n{ended.detail}")

    def _heartbeat(self) -> None:
        """Vouch for the live children's runs (a child, or a Ray task waiting for a node, can
        take a while to start) and pass on cancel requests."""
        for run_id, claim in list(self.children.items()):
            if claim.job.poll() is not None:
                continue
            # Before our heartbeat's write: a hung process may hold SQLite's write lock, and
            # the stall watch reads only, so it can still kill it.
            if self._watch_stall(run_id, claim):
                continue
            if not self.store.heartbeat(run_id, claim.owner):
                run = self.store.get_run(run_id)
                if run is not None and run.status == "running":
                    # Taken from us (we looked dead to another worker): this attempt ends now.
                    claim.job.kill()
                # Otherwise the child has just recorded its outcome: it is exiting by itself.
            elif self.store.cancel_requested(run_id):
                claim.job.stop()  # the child sees the request and records the run cancelled

    def _say(self, claim: _Claim, text: str) -> None:
        """A line in the run's log (its page shows it) and in the worker's."""
        line = f"[avnav worker] {text}"
        try:
            with open(claim.log, "a") as f:
                f.write(line + "\n")
        except OSError:
            pass  # a run folder gone or full: the worker's own log still has it
        print(f"worker {self.worker_id}: run {claim.job.run_id}: {text}", flush=True)

    def _watch_stall(self, run_id: int, claim: _Claim) -> bool:
        """Mark the run stalled or clear the mark, stop it, kill it (stalls.py); True once it
        is killed (the reaper re-queues it)."""
        run = self.store.get_run(run_id)
        if run is None or run.status != "running" or run.worker_id != claim.owner:
            return False
        watch, now = claim.watch, time.monotonic()
        action = watch.observe(run.update, run.phase, run.fps, run.frames_per_update, now)
        quiet, at = watch.quiet(now), f"update {run.update} ({run.phase or 'starting'})"
        if action == MARK:
            since = utcnow() - timedelta(seconds=quiet)
            watch.stalled = self.store.mark_stalled(run_id, claim.owner, since, quiet)
            if watch.stalled:
                self._say(claim, f"stalled: no progress for {quiet:.0f} s at {at}; its limit "
                          f"is {watch.limit:.0f} s")  # fmt: skip
        elif action == CLEAR:
            watch.stalled = not self.store.clear_stalled(run_id, claim.owner)
            if not watch.stalled:
                self._say(claim, f"moving again: {at}")
        elif action == STOP:
            self._say(claim, f"stalled for {quiet:.0f} s (AVNAV_STALL_KILL_S "
                      f"{self.stall_policy.kill_s:g}): asked to checkpoint and stop")  # fmt: skip
            claim.job.stop()
        elif action == KILL:
            claim.stalled = f"stalled for {quiet:.0f} s at {at}: killed"
            self._say(claim, f"did not stop within {watch.limit:.0f} s: killed; back to the "
                      "queue unless it used its last attempt")  # fmt: skip
            claim.job.kill()  # not waited on: the reaper finds it ended
            return True
        return False

    def step(self) -> None:
        """One pass of the loop (also used by tests). A database that cannot be written (a full
        disk) does not end the worker: it says so and tries again at the next pass."""
        try:
            self._pass()
        except StoreError as exc:
            if str(exc) != self._store_error:
                print(f"worker {self.worker_id}: {exc}; trying again", flush=True)
            self._store_error = str(exc)
        else:
            self._store_error = None

    def _pass(self) -> None:
        now = time.monotonic()
        if now - self._last_beat >= self.settings.heartbeat_interval:
            # One write per heartbeat interval, not per poll: many workers share one database.
            self._last_beat = now
            self.store.worker_alive(self.worker_id, self.capacity(), self.executor.name)
            self._heartbeat()
        # A script that logged with `import avnav` and died; only once this worker has been up
        # a whole timeout (the server may have been down, and the script unable to reach it).
        quiet = time.monotonic() - self._born >= self.settings.heartbeat_timeout
        if quiet:
            with self.store.write() as s:
                failed = ingest.fail_stale(s, self.settings.heartbeat_timeout)
            for run_id in failed:
                print(f"worker {self.worker_id}: run {run_id}'s script went quiet; failed",
                      flush=True)  # fmt: skip
        for run_id in self.store.requeue_stale(self.settings.heartbeat_timeout):
            print(
                f"worker {self.worker_id}: run {run_id} had a stale heartbeat; re-queued",
                flush=True,
            )
        self._reap()
        room = self.capacity()  # once per pass: with Ray it asks the cluster
        while not self.stopping and len(self.children) < room:
            self._claims += 1
            owner = f"{self.worker_id}/{self._claims}"
            run = self.store.claim(owner)
            if run is None:
                break
            self._start(run, owner)

    def run(self, exit_when_idle: bool = False) -> None:
        def ask_stop(*_):
            self.stopping = True

        signal.signal(signal.SIGTERM, ask_stop)
        signal.signal(signal.SIGINT, ask_stop)
        where = f" on {self.executor.name}" if self.executor.name != "local" else ""
        print(f"worker {self.worker_id}: watching {self.settings.database_url}{where}", flush=True)
        if self.notifier is not None:
            self.notifier.start()
        try:
            while not self.stopping:
                self.step()
                if exit_when_idle and not self.children and self._nothing_left():
                    break
                time.sleep(self.poll_seconds)
        finally:  # also on an error of the loop: our runs go back in the queue, not stale
            self.shutdown()

    def _nothing_left(self) -> bool:
        """No queued run and no running one: a running run of a dead worker will come back."""
        return not any(self.store.list_runs(status, limit=1) for status in ("queued", "running"))

    def shutdown(self, timeout: float = 120.0) -> None:
        """Ask every child to checkpoint and re-queue its run, then wait for them."""
        self.stopping = True
        for claim in self.children.values():
            claim.job.stop()
        deadline = time.monotonic() + timeout
        while self.children and time.monotonic() < deadline:
            self._reap()
            time.sleep(0.2)
        for claim in self.children.values():  # did not stop in time
            claim.job.kill()
        self._reap()
        self.store.worker_gone(self.worker_id)
        self.executor.close()
        if self.notifier is not None:
            self.notifier.stop()
