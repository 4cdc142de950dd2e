"""The seconds a run has left (the dashboard's ETA): the work still to do (the updates to
train, the val checks to come, the final test and modality probes) at the rates this process
has measured.

Training is timed per update: the mean of the last ``UPDATES_AVERAGED`` (an update's time
drifts as the policy's episodes meet new places). Evaluations are timed per episode: the phase
under way at its own rate once it has played a tenth of its episodes, the phases still to come
at the rate of the phases measured (each weighted half as much as the one after it: the
policy, and with it its episodes' lengths, changes), and before any evaluation ran, at a training
frame's time per step of the training episodes' mean length. An evaluation's time follows its
episodes' lengths, which change with the policy (an untrained agent often stops at once or
walks to the step limit, one with audio blanked walks to the limit): the phase under way is
measured, while what the ETA says of evaluations still to come is a forecast
(`benchmarks/bench_eta.py` replays finished runs: docs/BENCHMARKS.md).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

UPDATES_AVERAGED = 20
# A phase's own rate is trusted once it has played this share of its episodes: its first
# episodes to end are its shortest.
MEASURED_SHARE = 0.1
EARLIER_WEIGHT = 0.5  # each phase measured counts half as much as the one after it


def val_check_due(update: int, num_updates: int, eval_interval: int) -> bool:
    """Whether update ``update`` is followed by a val check: every ``eval_interval``-th and
    the last (the rule train() follows and the ETA counts by)."""
    return update == num_updates or bool(eval_interval and update % eval_interval == 0)


@dataclass
class _Phase:
    kind: str  # "val" (a val check of the update trained last) or "final"
    index: int  # a final phase's place in ``final_episodes``
    total: int
    began: float
    done: int = 0
    kept: int = 0  # episodes of kept draws: counted as done, not played (kept_draws.py)
    counted: float = 0.0  # when ``done`` was last counted

    def episode_seconds(self, share: float = 0.0) -> float | None:
        """Seconds per played episode up to the last count, once at least ``share`` of the
        phase's episodes to play are played."""
        played = self.done - self.kept
        if played <= 0 or played < share * (self.total - self.kept):
            return None
        return (self.counted - self.began) / played


class TimeLeft:
    """Follows one training process: ``at`` (the update it starts from), ``trained`` after
    each update, ``begin`` / ``played`` / ``kept`` in evaluations; ``seconds()`` is the ETA."""

    def __init__(
        self,
        num_updates: int,
        eval_interval: int,
        val_episodes: int,
        final_episodes: Sequence[int],
        frames_per_update: int,
        now: Callable[[], float] = time.monotonic,
    ):
        """``final_episodes``: the episodes of each phase of the final evaluation, in order
        (test, then the probes with audio and with vision blanked); empty without a test."""
        self.num_updates = num_updates
        self.eval_interval = eval_interval
        self.val_episodes = val_episodes
        self.final_episodes = list(final_episodes)
        self.frames_per_update = frames_per_update
        self.now = now
        self.update: int | None = None
        self._update_seconds: deque[float] = deque(maxlen=UPDATES_AVERAGED)
        self._episode_steps: float | None = None
        # The evaluation phases this process measured, seconds and episodes played, each earlier
        # one weighted by EARLIER_WEIGHT.
        self._evaluated = (0.0, 0.0)
        self._phase: _Phase | None = None
        self._check_pending = False  # the val check of ``update`` is still to come

    def at(self, update: int, check_pending: bool = False) -> None:
        """The run starts (or resumes) after ``update``; ``check_pending``: that update's val
        check is still to do (a run stopped during it)."""
        self.update = update
        self._check_pending = check_pending

    def trained(self, update: int, seconds: float, episode_steps: float | None = None) -> None:
        """Update ``update`` took ``seconds`` (rollout and PPO, not its val check);
        ``episode_steps``: the mean length of recent training episodes, if any ended."""
        self._end_phase()
        self.update = update
        self._check_pending = val_check_due(update, self.num_updates, self.eval_interval)
        self._update_seconds.append(seconds)
        if episode_steps is not None:
            self._episode_steps = episode_steps

    def begin(self, kind: str, total: int, index: int = 0) -> None:
        """An evaluation phase of ``total`` episodes starts: ``"val"`` (the val check of the
        update trained last) or ``"final"`` (``index``: its place in ``final_episodes``)."""
        if kind not in ("val", "final"):
            raise ValueError(f"kind={kind!r}: 'val' or 'final'")
        self._end_phase()
        self._check_pending = False
        self._phase = _Phase(kind, index, total, self.now())

    def played(self, done: int) -> None:
        """``done`` episodes of the phase under way are finished (kept ones included)."""
        if self._phase is not None:
            self._phase.done = done
            self._phase.counted = self.now()

    def kept(self, episodes: int) -> None:
        """``episodes`` of the phase under way come from kept draws (not played again)."""
        if self._phase is not None:
            self._phase.kept += episodes

    def _end_phase(self) -> None:
        phase = self._phase
        if phase is not None and phase.done > phase.kept:
            self._evaluated = self._with(phase)
        self._phase = None

    def _with(self, phase: _Phase) -> tuple[float, float]:
        """The measured evaluations (seconds, episodes) with ``phase`` as the latest."""
        seconds, played = self._evaluated
        return (
            EARLIER_WEIGHT * seconds + phase.counted - phase.began,
            EARLIER_WEIGHT * played + phase.done - phase.kept,
        )

    def checks_after(self, update: int) -> int:
        """Val checks of the updates after ``update``: every ``eval_interval``-th and the last."""
        n, every = self.num_updates, self.eval_interval
        if update >= n:
            return 0
        checks = n // every - update // every if every else 0
        return checks + (0 if every and n % every == 0 else 1)

    def seconds(self) -> float | None:
        """Seconds left, or None while a rate it needs is not measured yet (before the first
        update, or a val check before any update in this process)."""
        if self.update is None:
            return None
        per_update = (
            sum(self._update_seconds) / len(self._update_seconds) if self._update_seconds else None
        )
        phase = self._phase
        # The phase under way at its own rate once measured; the evaluations to come at the
        # rate of the phases measured, the latest weighted most (one phase's episodes may be far
        # from the next's: one val check's untrained agents walk to the step limit).
        current = phase.episode_seconds(MEASURED_SHARE) if phase else None
        seconds, played = self._with(phase) if current is not None else self._evaluated
        per_episode = seconds / played if played else None
        if per_episode is None and per_update is not None and self._episode_steps is not None:
            per_episode = per_update / self.frames_per_update * self._episode_steps
        if current is None:
            current = per_episode
        if current is None:
            return None
        left = 0.0
        if phase is not None:
            left += max(0, phase.total - phase.done) * current
            if phase.kind == "final":
                return left + sum(self.final_episodes[phase.index + 1 :]) * per_episode
        if self.update < self.num_updates:
            if per_update is None:
                return None
            left += (self.num_updates - self.update) * per_update
        checks = self.checks_after(self.update) + self._check_pending
        left += checks * self.val_episodes * per_episode
        return left + sum(self.final_episodes) * per_episode  # the final evaluation: to come


def duration_text(seconds: float | None) -> str:
    """``seconds`` for people, as the dashboard writes them: "45s", "12m 5s", "1h 2m"."""
    if seconds is None:
        return "—"
    if 0 < seconds < 1:
        return "< 1s"
    s = max(0, round(seconds))
    m, h = s // 60, s // 3600
    if s < 60:
        return f"{s}s"
    if m < 60:
        return f"{m}m {s % 60}s"
    if h < 48:
        return f"{h}h {m % 60}m"
    return f"{h // 24}d {h % 24}h"
