"""Where a worker's claimed runs train: child processes here, or Ray tasks on a cluster.

Either way one run is one ``python -m backend.child RUN_ID`` process, and the database stays
the source of truth: the child heartbeats, watches for a cancel and records how it ended. An
executor only starts that process somewhere, tells the worker when it has ended, and passes
on a request to stop (checkpoint and re-queue) or to die.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import psutil

from trainer.config import RunConfig

PR_SET_PDEATHSIG = 1
LOG_TAIL = 4000  # characters of a child's log kept in a failed run's error


def _die_with_parent(sig: int = signal.SIGKILL) -> None:  # in the child, between fork and exec
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, sig)
    except OSError:
        pass


def stop_with_parent() -> None:
    """A process that should wind down (SIGTERM) when the one that started it dies."""
    _die_with_parent(signal.SIGTERM)


def spawn_child(run_id: int, env: dict[str, str], log: Path) -> subprocess.Popen:
    """The run's training process, logging to ``log``; it dies with the process that spawns it."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "a") as f:
        return subprocess.Popen(
            [sys.executable, "-m", "backend.child", str(run_id)],
            env={**os.environ, **env},
            stdout=f,
            stderr=subprocess.STDOUT,
            preexec_fn=_die_with_parent,
        )


def log_tail(log: Path) -> str:
    return log.read_text(errors="replace")[-LOG_TAIL:] if log.exists() else ""


class ExecutorError(RuntimeError):
    """The executor cannot be used (Ray missing, cluster unreachable); the message says why."""


@dataclass(frozen=True)
class Ended:
    """How a job's process ended: its exit code (None if it never ran) and what it said;
    ``lost``: the machine under it went away (the run can resume elsewhere)."""

    code: int | None
    detail: str
    lost: bool = False


def describe_exit(code: int) -> str:
    """'exit code 1', 'killed by SIGKILL', or 'killed by signal 40' (a real-time signal has
    no name: valid_signals() lists it, signal.Signals does not)."""
    if code >= 0:
        return f"exit code {code}"
    try:
        return f"killed by {signal.Signals(-code).name}"
    except ValueError:
        return f"killed by signal {-code}"


def tree_rss_mb(pid: int) -> float | None:
    """The resident memory of process ``pid`` and its children, in MiB; None once it is gone."""
    try:
        process = psutil.Process(pid)
        tree = [process, *process.children(recursive=True)]
    except psutil.Error:
        return None
    total = 0
    for p in tree:
        try:
            total += p.memory_info().rss
        except psutil.Error:  # a child that ended between the two calls
            pass
    return total / 2**20


def rss_mb(pid: int) -> float | None:
    """The resident memory of process ``pid`` alone, in MiB; None once it is gone."""
    try:
        return psutil.Process(pid).memory_info().rss / 2**20
    except psutil.Error:
        return None


def describe_end(code: int, rss_mb: float | None = None) -> str:
    """How a training process ended, for people. A SIGKILL nobody here sent is most often the
    kernel's out-of-memory killer, which says so only in the kernel log (dmesg: root only where
    kernel.dmesg_restrict is 1, unseen in a container), so nothing here reads it: the last RSS
    sampled before it died is the evidence the run's record keeps."""
    how = describe_exit(code)
    if code == -signal.SIGKILL:
        rss = f"RSS was {rss_mb:.0f} MB" if rss_mb is not None else "no RSS was sampled"
        how += f" (out of memory? {rss})"
    return how


def ended(code: int, log: Path, rss_mb: float | None = None) -> Ended:
    """A child process's end: killed by a signal (SIGKILL, the out-of-memory killer) counts as
    lost, like a machine going away: its run resumes from its checkpoint, not fails.
    ``rss_mb``: the process's memory as last sampled while it ran."""
    detail = log_tail(log)
    if code < 0:
        detail = f"the training process was {describe_end(code, rss_mb)}\n{detail}"
    return Ended(code, detail, lost=code < 0)


class Job(Protocol):
    run_id: int

    def poll(self) -> Ended | None:
        """None while the run's process is running or waiting for resources."""

    def stop(self) -> None:
        """Ask the run to checkpoint and stop at its next update (the child records why)."""

    def kill(self) -> None: ...


class Executor(Protocol):
    name: str

    def capacity(self) -> int:
        """How many runs to hold at once when the user did not say (--max-parallel)."""

    def start(self, run_id: int, config: RunConfig, env: dict[str, str], log: Path) -> Job: ...

    def close(self) -> None: ...


@dataclass
class LocalJob:
    run_id: int
    process: subprocess.Popen
    log: Path
    rss_mb: float | None = None  # as last sampled: what a killed process's record says it had

    def poll(self) -> Ended | None:
        code = self.process.poll()
        if code is None:
            # Sampled at every poll (a worker pass, about a second): psutil reads /proc.
            self.rss_mb = tree_rss_mb(self.process.pid) or self.rss_mb
            return None
        return ended(code, self.log, self.rss_mb)

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.process.kill()


class LocalExecutor:
    """Child processes on this machine, sharing its cores."""

    name = "local"

    def __init__(self, max_parallel: int = 1):
        self.max_parallel = max_parallel

    def capacity(self) -> int:
        return self.max_parallel

    def start(self, run_id: int, config: RunConfig, env: dict[str, str], log: Path) -> LocalJob:
        # Share the cores: N runs with all cores each would thrash (OpenMP spin-waits).
        threads = os.environ.get("AVNAV_TORCH_THREADS") or str(
            max(1, (os.cpu_count() or 1) // self.max_parallel)
        )
        process = spawn_child(run_id, {**env, "AVNAV_TORCH_THREADS": threads}, log)
        return LocalJob(run_id, process, log)

    def close(self) -> None:
        pass
