"""The run's log for people: a Tracker that writes one short, timestamped line per thing worth
reading (what the run is doing, a training summary now and then, every evaluation's result,
checkpoints, how it ended) to a text stream.

A worker's training process writes it to the run folder's ``worker.log`` (with anything else
the process prints: warnings, a traceback), which the dashboard's Log panel shows.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

from .time_left import duration_text

# The training keys a summary line shows, in this order, and how.
SUMMARY = (("train/spl", "SPL", 100, ".1f", " %"), ("train/success", "SR", 100, ".1f", " %"),
           ("train/return", "return", 1, ".2f", ""), ("loss/entropy", "entropy", 1, ".2f", ""),
           ("perf/fps", "", 1, ".0f", " frames/s"))  # fmt: skip


class ConsoleSink:
    def __init__(self, stream: TextIO | None = None, summary_seconds: float = 30.0):
        self.stream = stream or sys.stdout
        self.summary_seconds = summary_seconds
        self._last_summary = -float("inf")
        self._phase: str | None = None
        self._eta: float | None = None  # the run's ETA, as the last status said it

    def _line(self, text: str) -> None:
        stamp = time.strftime("%H:%M:%S", time.gmtime())
        self.stream.write(f"{stamp} {text}\n")
        self.stream.flush()

    def log_scalars(self, update: int, env_steps: int, values: dict[str, float]) -> None:
        for split in ("val", "test", "probe/audio", "probe/visual"):
            if f"{split}/spl" in values:
                scores = " · ".join(
                    f"{name} {100 * values[f'{split}/{key}']:.1f}"
                    for key, name in (("spl", "SPL"), ("sr", "SR"), ("sna", "SNA"))
                    if f"{split}/{key}" in values
                )
                self._line(f"{split.replace('/', ' ')} at update {update}: {scores} %")
        now = time.monotonic()
        if "perf/fps" in values and now - self._last_summary >= self.summary_seconds:
            self._last_summary = now
            parts = [
                f"{name} {scale * values[key]:{fmt}}{unit}".strip()
                for key, name, scale, fmt, unit in SUMMARY
                if key in values
            ]
            if self._eta is not None:
                parts.append(f"{duration_text(self._eta)} left")
            self._line(f"update {update} ({env_steps:,} frames): " + " · ".join(parts))

    def log_episodes(self, update: int, env_steps: int, kind: str, episodes) -> None:
        pass  # their summaries come as scalars

    def log_checkpoint(self, update: int, env_steps: int, path: str, metrics: dict) -> None:
        self._line(f"checkpoint at update {update}")

    def set_status(self, status: str, **info) -> None:
        phase = info.get("phase")
        if "eta_seconds" in info or status != "running":
            self._eta = info.get("eta_seconds")
        if status != "running":
            detail = f": {info['error'].strip().splitlines()[-1]}" if info.get("error") else ""
            self._line(f"{status}{detail}")
            self._phase = None
        elif phase and phase != self._phase:
            # An evaluation's count (episodes_done) moves every few seconds: one line per
            # phase, not per count.
            self._phase = phase
            self._line(phase)

    def resume_from(self, update: int) -> None:
        if update > 0:  # a fresh run "resumes" from update 0: nothing to say
            self._line(f"resuming from the checkpoint at update {update}")

    def close(self) -> None:
        self.stream.flush()
