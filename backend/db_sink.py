"""The database sink: the trainer's ``Tracker`` writing into the experiment store.

Points and episodes are buffered and written at most every ``flush_seconds`` (and before every
checkpoint and on close), in bulk: a killed run loses at most the last second of points, and
never points that a recorded checkpoint covers, so resuming from the latest recorded
checkpoint leaves no gap. The run's process is its only writer: with a ``worker_id`` every
write checks, in its transaction, that this attempt still owns the run, so a run taken over
after a stale heartbeat never gets points from two attempts.
"""

from __future__ import annotations

import math
import time

from trainer.tracking import EPISODE_FIELDS, EpisodeRecord, phase_text

from .store import RunLost, Store


class DBSink:
    def __init__(
        self, store: Store, run_id: int, worker_id: str | None = None, flush_seconds: float = 1.0
    ):
        self.store = store
        self.run_id = run_id
        self.worker_id = worker_id
        self.flush_seconds = flush_seconds
        self.lost = False  # set once the run was taken from this attempt: writes stop
        self._points: list[tuple[int, int, str, float]] = []
        self._episodes: list[dict] = []
        self._flushed = time.monotonic()

    def log_scalars(self, update: int, env_steps: int, values: dict[str, float]) -> None:
        # An undefined value (explained variance of equal returns) has no point on a curve,
        # and SQLite would store NaN as NULL: leave it out.
        self._points += [
            (update, env_steps, k, float(v)) for k, v in values.items() if math.isfinite(v)
        ]
        self._maybe_flush()

    def log_episodes(
        self, update: int, env_steps: int, kind: str, episodes: list[EpisodeRecord]
    ) -> None:
        for e in episodes:
            row = {f: getattr(e, f) for f in EPISODE_FIELDS}
            self._episodes.append({"update": update, "env_steps": env_steps, "kind": kind, **row})
        self._maybe_flush()

    def log_checkpoint(self, update: int, env_steps: int, path: str, metrics: dict) -> None:
        self.flush()  # every point the checkpoint covers is stored before the checkpoint is
        self._guarded(self.store.add_checkpoint, update, env_steps, str(path), dict(metrics))

    def set_status(self, status: str, **info) -> None:
        # Progress of a running run doubles as a heartbeat; the final status is the worker's.
        if status == "running" and self.worker_id is not None and not self.lost:
            if "phase" in info:  # the dashboard shows the phase and its count as one line
                count = {k: info.pop(k, None) for k in ("episodes_done", "episodes_total")}
                info["phase"] = phase_text(info["phase"], **count)
            if not self.store.heartbeat(self.run_id, self.worker_id, **info):
                self.lost = True

    def resume_from(self, update: int) -> None:
        self.flush()
        self._guarded(self.store.truncate_after, update)

    def _guarded(self, write, *args) -> None:
        """A write that only happens while this attempt still owns the run."""
        if self.lost:
            return
        try:
            write(self.run_id, *args, owner=self.worker_id)
        except RunLost:
            self.lost = True

    def _maybe_flush(self) -> None:
        if time.monotonic() - self._flushed >= self.flush_seconds:
            self.flush()

    def flush(self) -> None:
        points, episodes = self._points, self._episodes
        self._points, self._episodes = [], []
        self._guarded(self.store.add_points, points)
        self._guarded(self.store.add_episodes, episodes)
        self._flushed = time.monotonic()

    def close(self) -> None:
        self.flush()
