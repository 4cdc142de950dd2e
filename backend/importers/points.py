"""Scalars of one run on their way into the store: named (names.Keys), checked, written
``ingest.CHUNK`` at a time inside the caller's transaction, so memory stays bounded whatever the
size of the event files."""

from __future__ import annotations

import math
import time
from collections.abc import Iterable

from sqlalchemy.orm import Session

from .. import ingest
from . import ImportReport, Progress
from .names import Keys

PROGRESS_SECONDS = 1.0


class Points:
    def __init__(self, keys: Keys, where: str, progress: Progress = None):
        self.keys = keys
        self.where = where
        self.progress = progress
        self.read = 0
        self.written = 0
        self._nonfinite: dict[str, list] = {}  # key -> [count, first step, first value]
        self._problems: list[str] = []
        self._said = time.monotonic()
        self._pending = [0, 0]  # written, already there: since the last commit

    def write(self, s: Session, run_id: int, rows: Iterable[tuple[str, int, float, float]]) -> int:
        """Store ``rows`` of (tag, step, value, wall_time) that the run does not have yet; the
        number written. A NaN or infinite value is left out (counted per key, see notes). The
        counts reach the report with ``commit`` once the transaction is."""
        keys, isfinite, chunk = self.keys, math.isfinite, []
        written = 0
        for tag, step, value, wall in rows:
            key = keys(tag)
            if key is None:
                continue
            if not isfinite(value):
                bad = self._nonfinite.setdefault(key, [0, step, value])
                bad[0] += 1
                continue
            chunk.append([key, step, value, wall])  # a list: check_points' quick path
            if len(chunk) >= ingest.CHUNK:
                written += self._flush(s, run_id, chunk)
                chunk = []
        written += self._flush(s, run_id, chunk)
        return written

    def _flush(self, s, run_id, chunk) -> int:
        if not chunk:
            return 0
        good, problems = ingest.check_points(chunk)
        for p in problems:
            if p not in self._problems:
                self._problems.append(p)
        written = ingest.add_points(s, run_id, good)
        self.read += len(chunk)
        self.written += written
        self._pending[0] += written
        self._pending[1] += len(good) - written
        if self.progress and time.monotonic() - self._said >= PROGRESS_SECONDS:
            self.progress(f"{self.where}: {self.read:,} points read, {self.written:,} new")
            self._said = time.monotonic()
        return written

    def commit(self, report: ImportReport, folder: str) -> None:
        """The transaction that wrote the points since the last commit committed."""
        report.count(folder, points=self._pending[0], present=self._pending[1])
        self._pending = [0, 0]

    def rollback(self) -> None:
        self.written -= self._pending[0]
        self._pending = [0, 0]

    def notes(self) -> list[str]:
        """What was left out, per key, naming it (and the place it came from)."""
        out = [f"{self.where}: {n}" for n in self.keys.notes]
        for key, (n, step, value) in self._nonfinite.items():
            what = (
                f"{n:,} values are not finite (NaN or infinite), the first at step {step}"
                if n > 1
                else f"value {value} at step {step} is not finite"
            )
            out.append(f"{self.where}: {ingest.shown(key)}: {what}: left out")
        out += [f"{self.where}: {p}" for p in self._problems[:20]]
        if len(self._problems) > 20:
            out.append(f"{self.where}: and {len(self._problems) - 20} more problems of points")
        return out
