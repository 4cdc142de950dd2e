"""A run's spool: everything it logged, on local disk first, then sent.

A folder per run: ``run.json`` (what opens the run: its key, name, config, tags, where it goes),
``log.jsonl`` (one line per batch of points and episodes, then one ``finish`` line) and ``sent``
(how many bytes of ``log.jsonl`` the store has acknowledged). The sender sends from ``sent``
on; since the store keeps a point once per (key, step), a line sent twice (acknowledged but
not yet recorded as sent when the process died) changes nothing. ``avnav sync DIR`` sends what
a spool still holds once the store can be reached.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path

RUN_FILE = "run.json"
LOG_FILE = "log.jsonl"
SENT_FILE = "sent"
LOCK_FILE = "lock"  # held (flock) by the process writing or sending the spool
# Points (episodes) per line at most. One json.dumps holds the interpreter's lock for all of its
# line, so a script logging a burst is never held up for longer than one short line takes
# (~1 ms); and a batch of lines stays within what the server takes in one request.
LINE_POINTS = 5_000
LINE_EPISODES = 200
LINE_PLANS = 10  # the server takes 50 a request


def default_root() -> Path:
    """$AVNAV_SPOOL, else ./avnav-spool."""
    return Path(os.environ.get("AVNAV_SPOOL") or "avnav-spool")


class Spool:
    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.log_path = self.folder / LOG_FILE
        self._log = None
        self._held = None

    def hold(self) -> bool:
        """Take the spool for this process (a live run, or a sync); False when another holds
        it: ``avnav sync`` leaves alone a spool whose script is still logging into it."""
        try:
            import fcntl
        except ImportError:  # no advisory locks here (Windows): nothing to check
            return True
        f = open(self.folder / LOCK_FILE, "a")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            return False
        self._held = f
        return True

    @classmethod
    def create(cls, folder: Path, spec: dict) -> Spool:
        folder.mkdir(parents=True, exist_ok=True)
        spool = cls(folder)
        if not (folder / RUN_FILE).exists():
            tmp = folder / (RUN_FILE + ".tmp")
            tmp.write_text(json.dumps(spec))
            os.replace(tmp, folder / RUN_FILE)
        return spool

    def spec(self) -> dict:
        return json.loads((self.folder / RUN_FILE).read_text())

    def append(self, record: dict) -> None:
        """One line (several for a large record); flushed, so a killed script loses at most the
        line being written."""
        if self._log is None:
            self._log = open(self.log_path, "a", encoding="utf-8")
            if self._log.tell() and not _ends_a_line(self.log_path):
                self._log.write("\n")  # a killed writer's torn line ends here, alone
        for part in _lines(record):
            self._log.write(json.dumps(part, allow_nan=False, separators=(",", ":")) + "\n")
        self._log.flush()

    def sent(self) -> int:
        try:
            return int((self.folder / SENT_FILE).read_text() or 0)
        except (FileNotFoundError, ValueError):
            return 0

    def mark_sent(self, offset: int) -> None:
        tmp = self.folder / (SENT_FILE + ".tmp")
        tmp.write_text(str(offset))
        os.replace(tmp, self.folder / SENT_FILE)

    def unsent(
        self, most_points: int = 20_000, most_episodes: int = 1_000, most_plans: int = 20
    ) -> Iterator[tuple[list[dict], int]]:
        """Batches of the complete lines not yet sent, each with the offset after it: lines
        are joined until ``most_points`` (a torn last line, from a killed writer, is left)."""
        try:
            f = open(self.log_path, "rb")
        except FileNotFoundError:
            return
        with f:
            f.seek(self.sent())
            batch, points, episodes, plans, end = [], 0, 0, 0, f.tell()
            for line in f:
                if not line.endswith(b"\n"):
                    break
                try:
                    record = json.loads(line)
                except ValueError:
                    end += len(line)  # damaged: skipped, never blocks what follows
                    continue
                end += len(line)
                batch.append(record)
                points += len(record.get("points", ()))
                episodes += len(record.get("episodes", ()))
                plans += len(record.get("floor_plans", ()))
                full = points >= most_points or episodes >= most_episodes or plans >= most_plans
                if full or "finish" in record:
                    yield batch, end
                    batch, points, episodes, plans = [], 0, 0, 0
            if batch:
                yield batch, end

    def pending_bytes(self) -> int:
        try:
            return self.log_path.stat().st_size - self.sent()
        except FileNotFoundError:
            return 0

    def close(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None
        if self._held is not None:
            self._held.close()  # releases the lock
            self._held = None


def _ends_a_line(path: Path) -> bool:
    with open(path, "rb") as f:
        f.seek(-1, os.SEEK_END)
        return f.read(1) == b"\n"


def _lines(record: dict) -> Iterator[dict]:
    """A record cut into lines of at most LINE_POINTS points and LINE_EPISODES episodes."""
    points, episodes = record.get("points", ()), record.get("episodes", ())
    plans = record.get("floor_plans", ())
    if len(points) <= LINE_POINTS and len(episodes) <= LINE_EPISODES and len(plans) <= LINE_PLANS:
        yield record
        return
    for i in range(0, len(points), LINE_POINTS):
        yield {"points": points[i : i + LINE_POINTS]}
    for i in range(0, len(episodes), LINE_EPISODES):
        yield {"episodes": episodes[i : i + LINE_EPISODES]}
    for i in range(0, len(plans), LINE_PLANS):
        yield {"floor_plans": plans[i : i + LINE_PLANS]}


def spools(folder: Path) -> list[Path]:
    """The run spools in ``folder``: itself if it is one, else its sub-folders that are."""
    folder = Path(folder)
    if (folder / RUN_FILE).is_file():
        return [folder]
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such folder")
    return sorted(p for p in folder.iterdir() if (p / RUN_FILE).is_file())
