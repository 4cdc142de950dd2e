"""When the queue will be done: each waiting run's expected duration, from the finished runs that
did the same work, laid onto the live workers' slots in the order they claim runs (oldest first).

A sweep of ten study runs is half a day of CPU; a researcher wants to know whether it is done
tonight or tomorrow. A running run's time left is its own ETA (trainer/time_left.py, measured by
its trainer); a queued run has not started, so its duration is the median wall-clock of the
latest finished runs on this database that did the same work (WORK_FIELDS: as many updates,
envs and evaluations, on the same device and precision), whatever their fusion, seed or sound
split: on the study's runs those changed a run's time less than the machine's load did, and
pooling them times a queue better than matching the fusion too (docs/BENCHMARKS.md, "The
queue's forecast"). Only runs that finished in one attempt count: a resumed run's wall-clock
includes the time it waited between attempts. Runs imported from bundles trained elsewhere and
do not count either.
"""

from __future__ import annotations

import heapq
import statistics
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import select

from .models import Run
from .store import Store

# The config fields that set a run's work: how many frames it trains and evaluates, on what.
WORK_FIELDS = (
    "dataset", "visual", "audio", "num_envs", "rollout_steps", "num_updates", "ppo_epochs",
    "eval_interval", "eval_episodes", "eval_max_episode_steps", "test_episodes", "test_draws",
    "probe", "device", "precision", "torch_threads",
)  # fmt: skip
# Fields a worker resolves when it claims a run ("auto" -> what its machine has): a queued
# run's "auto" matches whatever the finished runs were resolved to.
RESOLVED_AT_CLAIM = ("device", "precision")
# The machine a run trains on changes from day to day: the latest runs say most about the next.
RECENT = 5


@dataclass(frozen=True)
class Expected:
    """A queued run's expected duration: the median of ``runs`` finished runs, or unknown."""

    seconds: float | None = None
    runs: int = 0


@dataclass(frozen=True)
class Slot:
    """One run in the forecast: when it starts and when it is done, seconds from now."""

    id: int
    status: str
    expected: Expected
    starts_in: float | None
    done_in: float | None


@dataclass(frozen=True)
class Forecast:
    slots: int  # runs the live workers take at once
    runs: list[Slot]  # the running runs, then the queued ones in the order they are taken

    @property
    def done_in(self) -> float | None:
        """Seconds until the last run is done; None when some run's time is unknown."""
        ends = [r.done_in for r in self.runs]
        if None in ends:
            return None
        return max(ends, default=0.0)

    @property
    def work_seconds(self) -> float | None:
        """Seconds of running left in all of them (one slot's worth), whatever the slots."""
        left = [_left(r) for r in self.runs]
        return sum(left) if None not in left else None


def _left(slot: Slot) -> float | None:
    if slot.done_in is not None and slot.starts_in is not None:
        return slot.done_in - slot.starts_in
    return slot.expected.seconds


def _work(config: dict, wildcards: set[str]) -> tuple:
    return tuple(None if f in wildcards else repr(config.get(f)) for f in WORK_FIELDS)


def expected_duration(config: dict, finished: list[tuple[dict, float]]) -> Expected:
    """The median duration of the latest finished runs (config, seconds; oldest first) that did
    the same work as a run of ``config``."""
    wildcards = {f for f in RESOLVED_AT_CLAIM if config.get(f) == "auto"}
    want = _work(config, wildcards)
    same = [seconds for c, seconds in finished if _work(c, wildcards) == want][-RECENT:]
    return Expected(statistics.median(same), len(same)) if same else Expected()


def plan(
    running: list[tuple[int, float | None, Expected, float]],
    queued: list[tuple[int, Expected]],
    slots: int,
) -> Forecast:
    """Lay runs onto ``slots``: the running ones (id, ETA, expected, progress) where they are,
    the queued (id, expected) in turn, each on the slot that frees first.

    A running run with no ETA yet counts its expected duration for the share of updates left.
    A run whose end is unknown holds its slot for good, so the runs after it wait on the other
    slots; with no live worker nothing starts. More running runs than slots (a worker's
    ``--max-parallel`` lowered under it) count as that many slots."""
    out: list[Slot] = []
    free: list[float] = []  # when each slot frees, seconds from now
    for run_id, eta, expected, progress in running:
        left = eta
        if left is None and expected.seconds is not None:
            left = expected.seconds * max(0.0, 1.0 - progress)
        out.append(Slot(run_id, "running", expected, 0.0, left))
        if left is not None:
            free.append(left)
    free = free + [0.0] * max(0, slots - len(running)) if slots else []
    heapq.heapify(free)
    for run_id, expected in queued:
        start = heapq.heappop(free) if free else None
        end = None if start is None or expected.seconds is None else start + expected.seconds
        if end is not None:
            heapq.heappush(free, end)
        out.append(Slot(run_id, "queued", expected, start, end))
    return Forecast(slots, out)


def durations(store: Store, imported: bool = False) -> list[tuple[dict, float, datetime]]:
    """(config, wall-clock seconds, finished at) of the finished runs that time a queue, oldest
    first: one attempt each, trained here unless ``imported`` (bundles keep their timestamps)."""
    where = [Run.status == "finished", Run.attempts == 1]
    if not imported:
        where.append(Run.run_dir.is_not(None))
    with store.read() as s:
        rows = s.execute(
            select(Run.config, Run.started_at, Run.finished_at)
            .where(*where)
            .order_by(Run.finished_at)
        ).all()
    return [
        (config, (end - start).total_seconds(), end)
        for config, start, end in rows
        if start is not None and end is not None and end > start
    ]


def forecast(store: Store, heartbeat_timeout: float) -> Forecast:
    """The queue's forecast now: the running and queued runs, the live workers' slots."""
    finished = [(config, seconds) for config, seconds, _ in durations(store)]
    with store.read() as s:
        active = s.execute(
            select(Run.id, Run.status, Run.config, Run.eta_seconds, Run.progress)
            .where(Run.status.in_(("running", "queued")))
            .order_by(Run.id)
        ).all()
    slots = sum(w.max_parallel for w in store.active_workers(heartbeat_timeout))
    running, queued = [], []
    for run_id, status, config, eta, progress in active:
        expected = expected_duration(config, finished)
        if status == "running":
            running.append((run_id, eta, expected, progress or 0.0))
        else:
            queued.append((run_id, expected))
    return plan(running, queued, slots)
