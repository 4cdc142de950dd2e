"""``avnav worker --executor ray``: each claimed run is one Ray task on a cluster.

The task reserves the run's ``cpus`` and ``gpus`` (RunConfig), so Ray places a sweep's runs
where there is room, and starts the same child process a local worker would. The database
stays the source of truth: the child heartbeats, sees a cancel and records its outcome; this
worker only vouches for runs still waiting for resources, re-queues a run whose node or Ray
worker died (it resumes from its checkpoint under a new claim), and turns a task that raised
into a failed run with Ray's error.

This process is a Ray driver, so it runs on a node of the cluster (the head, or a node with
``--num-cpus 0``). Every node needs the project installed (the same image) and must reach the
database and the runs folder at the same URL and path: Postgres and shared storage.
"""

from __future__ import annotations

import math
import os
import signal
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from trainer.config import RunConfig

from .executors import (
    LOG_TAIL,
    Ended,
    ExecutorError,
    ended,
    log_tail,
    spawn_child,
    tree_rss_mb,
)

try:
    import ray
except ImportError:  # an optional dependency: only this executor needs it
    ray = None

STOP_SECONDS = 120  # a stopping run's last update and checkpoint


def train_run(run_id: int, env: dict[str, str], log: str) -> Ended:
    """The Ray task: the run's child process, on whichever node Ray chose."""
    process = spawn_child(run_id, env, Path(log))
    rss = None  # as last sampled, for the record of a process the OOM killer ends
    try:
        # Poll, not wait(): ray.cancel()'s KeyboardInterrupt cannot break into a blocking
        # waitpid, only into Python code between sleeps.
        while (code := process.poll()) is None:
            rss = tree_rss_mb(process.pid) or rss
            time.sleep(0.5)
    except KeyboardInterrupt:  # ray.cancel(): checkpoint and let the child record why it stops
        process.send_signal(signal.SIGTERM)
        try:
            code = process.wait(timeout=STOP_SECONDS)
        except subprocess.TimeoutExpired:
            process.kill()
            code = process.wait()
    return ended(code, Path(log), rss)


def _check_reachable(address: str | None, timeout: float = 5.0) -> None:
    """Fail in seconds on a wrong HOST:PORT: ray.init() retries one for minutes."""
    host, sep, port = (address or "").rpartition(":")
    if not sep or not port.isdigit() or "/" in host:
        return  # None, "auto", "local" or "ray://...": Ray resolves those itself
    try:
        socket.create_connection((host, int(port)), timeout=timeout).close()
    except OSError as exc:
        raise ExecutorError(
            f"no Ray head answers at {address} ({exc.strerror or exc}); start one with "
            f"`ray start --head` or pass its address with --ray-address"
        ) from None


@dataclass
class RayJob:
    run_id: int
    ref: object  # ray.ObjectRef
    log: Path
    stopping: bool = False

    def poll(self) -> Ended | None:
        ready, _ = ray.wait([self.ref], timeout=0)
        if not ready:
            return None
        try:
            return ray.get(self.ref)
        except ray.exceptions.TaskCancelledError:  # also when cancelled while it ran
            return Ended(None, log_tail(self.log) or "Ray cancelled the task before it started")
        except ray.exceptions.RayTaskError as exc:  # the task itself raised
            return Ended(None, f"Ray: {exc}"[-LOG_TAIL:])
        except ray.exceptions.RayError as exc:  # its Ray worker or node died
            return Ended(None, f"Ray: {exc}"[-LOG_TAIL:], lost=True)

    def stop(self) -> None:
        if not self.stopping:  # one KeyboardInterrupt: a second would cut the checkpoint short
            self.stopping = True
            ray.cancel(self.ref)

    def kill(self) -> None:
        ray.cancel(self.ref, force=True)


class RayExecutor:
    name = "ray"

    def __init__(self, address: str | None = None):
        if ray is None:
            raise ExecutorError(
                "--executor ray needs Ray: pip install 'avnav-lab[ray]' (or pip install ray)"
            )
        _check_reachable(address)
        try:
            # address None: RAY_ADDRESS, else the Ray last started here by `ray start`, else a
            # new Ray instance of our own.
            ray.init(address=address, log_to_driver=False, configure_logging=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise ExecutorError(f"cannot reach the Ray cluster at {address!r}: {exc}") from None
        self._task = ray.remote(train_run)

    def capacity(self) -> int:
        """One run per CPU of the cluster as it is now (it may grow or shrink)."""
        return max(1, int(ray.cluster_resources().get("CPU", 1)))

    def check_fits(self, config: RunConfig) -> None:
        """A run no node can take would wait forever: fail it with the reason instead."""
        nodes = [n["Resources"] for n in ray.nodes() if n.get("Alive")]
        for name, want in (("CPU", config.cpus), ("GPU", config.gpus)):
            largest = max((n.get(name, 0.0) for n in nodes), default=0.0)
            if want > largest:
                raise ValueError(
                    f"the run asks for {want:g} {name} (RunConfig {name.lower()}s) but no node "
                    f"of the Ray cluster has that many (the largest has {largest:g})"
                )

    def start(self, run_id: int, config: RunConfig, env: dict[str, str], log: Path) -> RayJob:
        self.check_fits(config)
        threads = os.environ.get("AVNAV_TORCH_THREADS") or str(max(1, math.ceil(config.cpus)))
        ref = self._task.options(
            num_cpus=config.cpus,
            num_gpus=config.gpus,
            name=f"avnav-run-{run_id}",
            # No retries by Ray: a retry would write as the same claim as an attempt that may
            # still be alive behind a partition. The worker re-queues a lost run instead, and
            # its next claim gets a new owner id.
            max_retries=0,
        ).remote(run_id, {**env, "AVNAV_TORCH_THREADS": threads}, str(log))
        return RayJob(run_id, ref, log)

    def close(self) -> None:
        ray.shutdown()
