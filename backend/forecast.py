"""When the queue will be done: each waiting run's expected duration, from the finished runs that
did the same work, laid onto the live workers' slots in the order they claim runs (oldest first).

A sweep of ten study runs is half a day of CPU; a researcher wants to know whether it is done
tonight or tomorrow. A running run's time left is its own ETA (trainer/time_left.py, measured by
its trainer); a queued run has not started, so its duration is the median of what the latest
finished runs on this database that did the same work took (WORK_FIELDS: as many updates,
envs and evaluations, the same device setting and precision), whatever their fusion, seed or
sound split: on the study's runs those changed a run's time less than the machine's load did,
and pooling them timed the runs better than matching the fusion too (docs/BENCHMARKS.md, "The
queue's forecast"). What a run took is the seconds its attempts trained (runs.trained_seconds,
counted by each attempt's process), not its start to end, which counts the waits between
attempts. Runs imported from bundles trained elsewhere and time nothing.

Not modelled: under Ray, a run that needs more CPUs or a GPU than are free waits inside Ray
while it counts as running; and a worker's runs share its cores, so what a run takes depends on
how many ran beside it (its ``--max-parallel``).
"""

from __future__ import annotations

import heapq
import statistics
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta

from sqlalchemy import select

from trainer.config import RunConfig

from .models import Run
from .store import Store, utcnow

# The config fields that set a run's work: how many frames it trains and evaluates, on what.
WORK_FIELDS = (
    "dataset", "visual", "audio", "num_envs", "rollout_steps", "num_updates", "ppo_epochs",
    "eval_interval", "eval_episodes", "eval_max_episode_steps", "test_episodes", "test_draws",
    "probe", "device", "precision", "torch_threads",
)  # fmt: skip
# The machine a run trains on changes from day to day: the latest runs say most about the next.
RECENT = 5
# Finished runs read to time a queue, the latest first: enough for every kind still in use.
HISTORY = 1000


@dataclass(frozen=True)
class Expected:
    """A run's expected duration: the median of ``runs`` finished runs, or unknown; with
    ``projected``, of ``runs`` running runs' own projections (seconds trained plus ETA)."""

    seconds: float | None = None
    runs: int = 0
    projected: bool = False


# A field a stored config lacks (saved before the field existed) had its default.
_DEFAULTS = RunConfig().model_dump()


def _work(config: dict, any_precision: bool = False) -> tuple:
    return tuple(
        None if any_precision and f == "precision" else repr(config.get(f, _DEFAULTS.get(f)))
        for f in WORK_FIELDS
    )


class Durations:
    """What finished runs took, by the work they did: ``finished`` is (config, seconds), oldest
    first. A finished run's config holds the precision it trained in, so a queued run's
    "auto" (resolved when it starts, from the machine) matches any precision.

    ``running`` (config, seconds trained so far + its ETA) times a work no finished run did:
    a study queued as N runs of one work has a forecast from its first run's ETA on, not only
    once that run has finished (said as ``projected``)."""

    def __init__(self, finished: list[tuple[dict, float]], running=()):
        self._tables = [self._index(finished), self._index(running)]

    @staticmethod
    def _index(timed) -> tuple[dict, dict]:
        same: dict[tuple, list[float]] = defaultdict(list)
        any_precision: dict[tuple, list[float]] = defaultdict(list)
        for config, seconds in timed:
            same[_work(config)].append(seconds)
            any_precision[_work(config, any_precision=True)].append(seconds)
        return same, any_precision

    def expected(self, config: dict) -> Expected:
        """The median duration of the latest finished runs that did the work of ``config``;
        if none, of the running runs' projections."""
        auto = config.get("precision") == "auto"
        for projected, (same, any_precision) in enumerate(self._tables):
            table = any_precision if auto else same
            latest = table.get(_work(config, any_precision=auto), [])[-RECENT:]
            if latest:
                return Expected(statistics.median(latest), len(latest), bool(projected))
        return Expected()


@dataclass(frozen=True)
class Active:
    """A run the queue still holds: training on a slot, or waiting for one."""

    id: int
    status: str  # as stored: "running" or "queued"
    expected: Expected
    progress: float = 0.0
    eta: float | None = None  # a running run's own ETA
    on_slot: bool = False  # running on a live worker (a dead worker's run waits again)

    @property
    def left(self) -> float | None:
        """Seconds it still has to train: its ETA, else its expected duration for the share of
        updates left (a run queued again resumes from its checkpoint)."""
        if self.eta is not None:
            return self.eta
        if self.expected.seconds is None:
            return None
        return self.expected.seconds * max(0.0, 1.0 - self.progress)


@dataclass(frozen=True)
class RunForecast:
    """When a run starts and when it is done, seconds from now (None: unknown)."""

    id: int
    status: str
    expected: Expected
    starts_in: float | None
    done_in: float | None


@dataclass(frozen=True)
class Forecast:
    slots: int  # runs the live workers take at once
    runs: list[RunForecast]  # those on a slot, then the waiting ones in the order taken
    work_seconds: float | None  # their training left, added up (None: some unknown)

    @property
    def done_in(self) -> float | None:
        """Seconds until the last run is done; None when some run's time is unknown."""
        return last_done(self.runs)


def last_done(runs: Sequence[RunForecast]) -> float | None:
    """Seconds until the last of ``runs`` is done (0 for none); None if one's end is unknown."""
    ends = [r.done_in for r in runs]
    return None if None in ends else max(ends, default=0.0)


def plan(runs: list[Active], slots: int) -> Forecast:
    """Lay ``runs`` onto ``slots``: those on a slot where they are, the others in turn (in the
    order given: the order workers take them), each on the slot that frees first.

    A run whose end is unknown holds its slot for good, so the runs after it wait on the other
    slots; with no live worker nothing starts. More running runs than slots (a worker's
    ``--max-parallel`` lowered under it) count as that many slots."""
    out: list[RunForecast] = []
    busy = [r for r in runs if r.on_slot]
    free: list[float] = []  # when each slot frees, seconds from now
    for r in busy:
        out.append(RunForecast(r.id, r.status, r.expected, 0.0, r.left))
        if r.left is not None:
            free.append(r.left)
    free = (free + [0.0] * max(0, slots - len(busy))) if slots else []
    heapq.heapify(free)
    for r in (r for r in runs if not r.on_slot):
        start = heapq.heappop(free) if free else None
        end = None if start is None or r.left is None else start + r.left
        if end is not None:
            heapq.heappush(free, end)
        out.append(RunForecast(r.id, r.status, r.expected, start, end))
    left = [r.left for r in runs]
    return Forecast(slots, out, None if None in left else sum(left))


def durations(store: Store, latest: int | None = HISTORY) -> list[tuple[dict, float, datetime]]:
    """(config, seconds trained, finished at) of the latest ``latest`` finished runs that
    counted their training (None: all), oldest first: the seconds their attempts trained, as
    each attempt measured it, so a run stopped and resumed counts its training and not its
    waits. Runs imported from bundles carry no such count: they trained elsewhere."""
    with store.read() as s:
        rows = s.execute(
            select(Run.config, Run.trained_seconds, Run.finished_at)
            .where(Run.status == "finished", Run.trained_seconds > 0)
            .order_by(Run.finished_at.desc())
            .limit(latest)
        ).all()
    return [tuple(row) for row in reversed(rows)]


def forecast(store: Store, heartbeat_timeout: float, extra: Sequence[dict] = ()) -> Forecast:
    """The queue's forecast now: the running and queued runs, the live workers' slots; with
    ``extra``, the configs of runs not queued yet (a sweep before it is submitted) queued after
    them, as ids -1, -2, ...

    A running run whose heartbeat is older than ``heartbeat_timeout`` lost its worker: one
    will queue it again, and it waits in its id's turn (unless it was asked to cancel: then
    it ends there). A live run asked to cancel is done."""
    stale = utcnow() - timedelta(seconds=heartbeat_timeout)
    with store.read() as s:
        rows = s.execute(
            select(Run.id, Run.status, Run.config, Run.eta_seconds, Run.progress,
                   Run.heartbeat_at, Run.cancel_requested, Run.trained_seconds)
            .where(Run.status.in_(("running", "queued")))
            .order_by(Run.id)
        ).all()  # fmt: skip
    # A live run's own projection of its whole duration: what it trained plus its ETA.
    projections = [
        (config, (trained or 0.0) + eta)
        for _, status, config, eta, _, beat, cancelling, trained in rows
        if status == "running" and eta is not None and not cancelling
        and beat is not None and beat >= stale
    ]  # fmt: skip
    finished = [(config, seconds) for config, seconds, _ in durations(store)]
    timings = Durations(finished, projections)
    runs = []
    for run_id, status, config, eta, progress, beat, cancelling, _ in rows:
        alive = status == "running" and beat is not None and beat >= stale
        if cancelling and not alive:
            continue  # its worker died: it is marked cancelled, never trained again
        runs.append(
            Active(
                run_id, status, timings.expected(config), progress or 0.0,
                eta=(0.0 if cancelling else eta) if alive else None, on_slot=alive,
            )
        )  # fmt: skip
    runs += [Active(-i, "queued", timings.expected(c)) for i, c in enumerate(extra, 1)]
    slots = sum(w.max_parallel for w in store.active_workers(heartbeat_timeout))
    return plan(runs, slots)


def estimate(store: Store, heartbeat_timeout: float, configs: Sequence[dict]) -> dict:
    """The queue's forecast with ``configs`` queued after the others (a sweep before it is
    submitted): how long each should take and when the last should be done (SweepEstimate's
    fields)."""
    whole = forecast(store, heartbeat_timeout, configs)
    mine = [r for r in whole.runs if r.id < 0]
    timed = [r.expected for r in mine if r.expected.seconds is not None]
    seconds = [e.seconds for e in timed]
    return {
        "timed": len(timed),
        "shortest_seconds": min(seconds, default=None),
        "longest_seconds": max(seconds, default=None),
        "timed_from": min((e.runs for e in timed), default=0),
        "projected": any(e.projected for e in timed),
        "work_seconds": sum(seconds) if len(timed) == len(mine) else None,
        "ahead": len(whole.runs) - len(mine),
        "slots": whole.slots,
        "done_in_seconds": last_done(mine),
    }
