"""Stalled runs: a running run that has stopped moving, told apart from one that is slow.

A run moves when its update or its phase changes (an evaluation moves its phase with every
episode, so a long val check is not a stall). Its stall limit is ``factor`` times its recent
update time (the frames of an update over its last frames/s), never less than ``floor_s``
(before its process has trained an update in this attempt, while it starts, loads torch and
builds its scenes, which a loaded machine or a large dataset can make long: ``kill_s``);
quiet for longer, it is *stalled*: its worker marks it so in the database (``runs.stalled_at``,
which the dashboard, ``GET /api/health`` and every other worker read), says so in the run's
log and records the event (notices.py). It clears by itself when the run moves again. Quiet
for ``kill_s`` (and at least one limit), it is asked to stop (SIGTERM: a run that can still
step checkpoints and re-queues itself); one that has not ended one limit later is killed, not
waited on, and re-queued like a run whose machine died.

Only the run's own worker judges it, on its own monotonic clock, from the row it reads at each
heartbeat: a watch per claim, so there is one judge per run however many workers share the
database, and no clocks of two machines are compared.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class StallPolicy:
    factor: float = 10.0
    floor_s: float = 120.0
    kill_s: float = 1800.0

    def limit(
        self, fps: float | None, frames_per_update: int, phase: str | None, trained: bool = True
    ) -> float:
        """Seconds without moving after which a run is stalled: k update times while it
        trains (its frames/s says how long one takes), the floor in other phases (a val
        check), the kill limit until its process has trained an update (``trained``)."""
        if not trained:
            return max(self.floor_s, self.kill_s)
        if phase == "training" and fps and fps > 0 and frames_per_update > 0:
            return max(self.floor_s, self.factor * frames_per_update / fps)
        return self.floor_s


# What the worker is told to do after an observation.
MARK, CLEAR, STOP, KILL = "mark", "clear", "stop", "kill"


class StallWatch:
    """One claimed run's stall state, fed with what its row says at each heartbeat."""

    def __init__(self, policy: StallPolicy, now: float):
        self.policy = policy
        self.seen: tuple | None = None
        self.moved_at = now  # monotonic
        self.limit = policy.limit(None, 0, None, trained=False)
        self.stalled = False  # as the database has it (set once the mark is written)
        self.stop_at: float | None = None  # when it was asked to stop
        self.trained = False  # its process has trained an update (said phase "training")

    def quiet(self, now: float) -> float:
        return now - self.moved_at

    def observe(self, update: int, phase: str | None, fps: float | None,
                frames_per_update: int, now: float) -> str | None:  # fmt: skip
        """The action the run needs now: MARK it stalled, CLEAR the mark, STOP it, KILL it, or
        None. A mark or clear the database did not take is asked for again next time."""
        state = (update, phase)
        if state != self.seen:
            self.seen, self.moved_at = state, now
            self.trained = self.trained or phase == "training"
            self.limit = self.policy.limit(fps, frames_per_update, phase, self.trained)
            self.stop_at = None
            return CLEAR if self.stalled else None
        quiet = now - self.moved_at
        if self.stop_at is not None:
            return KILL if now - self.stop_at >= self.limit else None
        if not self.stalled and quiet >= self.limit:
            return MARK  # marked (and told) before it is stopped
        if quiet >= max(self.policy.kill_s, self.limit):
            self.stop_at = now
            return STOP
        return None
