"""The experiment store: runs, sweeps, metric points, episodes and checkpoints in SQL.

Every write is one short transaction on the writer engine (BEGIN IMMEDIATE on SQLite); reads use
plain transactions. Claiming a run is a single conditional UPDATE, so two workers can never take
the same run: on SQLite the write lock serialises them, on Postgres ``FOR UPDATE SKIP LOCKED``
lets them take different ones.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import socket
import sqlite3
import threading
import time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import MISSING
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

import psycopg
from sqlalchemy import JSON, Engine, and_, delete, func, select, text, update
from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session

from trainer.config import RunConfig, resumed_config
from trainer.files import free_bytes, no_space
from trainer.tracking import stored_fields

from . import notices, rollups
from .db import StoreError, describe_error, open_engine, sqlite_path, writer
from .models import (
    Checkpoint,
    Episode,
    FloorPlan,
    MetricPoint,
    MetricRollup,
    Notification,
    Run,
    Sweep,
    Worker,
    utcnow,
)

# What a transaction can raise: SQLAlchemy's wrapped errors, and the drivers' own from the bulk
# inserts that go to the driver directly (_copy_rows).
DATABASE_ERRORS = (DBAPIError, sqlite3.Error, psycopg.Error)
# Whether the database takes writes is tried by a write at most this often (health is polled by
# every open dashboard, and SQLite has one writer at a time).
WRITE_PROBE_SECONDS = 10.0
PROBE_WAIT_SECONDS = 2.0  # what /api/health waits for a probe (it answers in ms when all is well)
# Less free than this on the disk under a SQLite file (a few hundred pages) fails its next
# writes or soon will: health says so before they fail.
LOW_SPACE_BYTES = 1 << 20

SCORE_COLUMNS = ("episode_id", "draw", "checkpoint_update", "blank_mode", "spl", "success", "sna",
                 "softspl", "update")  # fmt: skip


def remove_run_folder(folder: str | None, runs_dir: Path) -> Path | None:
    """Remove a deleted run's folder, only if it lies strictly inside the runs folder (never a
    path planted in the database); the path removed, or None."""
    root = runs_dir.resolve()
    if not folder or not (path := Path(folder).resolve()).is_relative_to(root) or path == root:
        return None
    shutil.rmtree(path, ignore_errors=True)
    return path


class RunStateError(ValueError):
    """The run is in a state that does not allow this (resume a running run, delete a queued
    one)."""


class RunLost(RuntimeError):
    """The run is no longer this worker's (it was re-queued or taken over): stop writing."""


def _copy_rows(s: Session, table: str, columns: Sequence[str], rows: Iterable[tuple]) -> None:
    """Rows straight through the driver: an ORM or Core insert builds each row's parameters in
    Python, which cost more than the database's own work (points with the incremental rollups:
    78k -> 267k points/s on SQLite, 45k -> 125k on Postgres; the shipped study's import 10.2 ->
    7.6 s; docs/BENCHMARKS.md). Postgres gets COPY, its bulk path; SQLite one prepared
    statement run for every row."""
    names = "(" + ", ".join(f'"{c}"' for c in columns) + ")"
    dbapi = s.connection().connection.driver_connection
    if s.get_bind().dialect.name == "postgresql":
        with dbapi.cursor() as cur, cur.copy(f"COPY {table} {names} FROM STDIN") as c:
            for row in rows:
                c.write_row(row)
        return
    marks = ", ".join("?" * len(columns))
    dbapi.executemany(f"INSERT INTO {table} {names} VALUES ({marks})", rows)


_POINT_COLUMNS = ("run_id", "key", "update", "env_steps", "value", "wall_time")


def _insert_points(s: Session, run_id: int, rows, now: float) -> None:
    """(update, env_steps, key, value) rows of a run, all written at ``now``."""
    _copy_rows(
        s, "metric_points", _POINT_COLUMNS, ((run_id, k, u, e, v, now) for u, e, k, v in rows)
    )


# An episode row's columns (all but its key) and what a row may leave out: the record's
# defaults, as the ORM would fill them for a row written before the field existed.
_EPISODE_COLUMNS = tuple(c.name for c in Episode.__table__.columns if c.name != "id")
_EPISODE_JSON = frozenset(c.name for c in Episode.__table__.columns if isinstance(c.type, JSON))
_EPISODE_DEFAULTS = {name: f.default for name, _, f in stored_fields() if f.default is not MISSING}


def _insert_episodes(s: Session, run_id: int, rows: Sequence[dict]) -> None:
    """Episode rows of a run (a run's final evaluation and a bundle import write 9,000), all
    checked before any is written; list fields go in as JSON text."""
    values = []
    for r in rows:
        row = {**_EPISODE_DEFAULTS, **r, "run_id": run_id}
        missing = [c for c in _EPISODE_COLUMNS if c not in row]
        if missing:
            raise ValueError(f"an episode row lacks {missing} (episode {r.get('episode_id')!r})")
        values.append(
            tuple(json.dumps(row[c]) if c in _EPISODE_JSON else row[c] for c in _EPISODE_COLUMNS)
        )
    if values:
        _copy_rows(s, "episodes", _EPISODE_COLUMNS, values)


def member_name(base: str, config: RunConfig, sweep: dict) -> str:
    """A sweep member's name: the sweep's, then the values its grid (and seeds) gave it, e.g.
    'primary fusion=crfn seed=2', so that the members of a sweep tell apart in every list."""
    fields = [k for k in sweep["grid"] if k != "seed"]
    if "seed" in sweep["grid"] or sweep.get("seeds", 1) > 1:
        fields.append("seed")
    values = " ".join(f"{k}={getattr(config, k)}" for k in fields)
    return f"{base} {values}".strip()[:200]


# What only a running run has: cleared whenever a run stops running.
NOT_RUNNING = {"phase": None, "eta_seconds": None, "stalled_at": None}
# What a running run's heartbeat may set (train()'s set_status info, and the child's count of
# the seconds the run has trained).
PROGRESS_FIELDS = (
    "progress", "update", "env_steps", "fps", "phase", "eta_seconds", "trained_seconds",
)  # fmt: skip
# What an attempt's end may set as well: the progress it got to (not what only runs have).
FINISH_FIELDS = tuple(f for f in PROGRESS_FIELDS if f not in NOT_RUNNING)


class Store:
    def __init__(self, url: str, engine: Engine | None = None):
        self.url = url
        self.engine = engine or open_engine(url)
        self._writer = writer(self.engine)
        self._probed_at, self._write_problem = -math.inf, None
        self._probing = threading.Lock()  # one write probe at a time (write_problem)

    # ---- sessions --------------------------------------------------------------------------

    def write(self) -> contextlib.AbstractContextManager[Session]:
        """A write transaction (BEGIN IMMEDIATE on SQLite: one writer at a time, no upgrade
        deadlock)."""
        return self._session(self._writer)

    def read(self) -> contextlib.AbstractContextManager[Session]:
        return self._session(self.engine)

    @contextlib.contextmanager
    def _session(self, engine: Engine) -> Iterator[Session]:
        """One transaction; a database error becomes a StoreError that says what is wrong."""
        try:
            with Session(engine, expire_on_commit=False) as s, s.begin():
                yield s
        except DATABASE_ERRORS as exc:
            raise StoreError(describe_error(self.url, exc)) from None

    def write_problem(self) -> str | None:
        """Why the database cannot be written now, or None: the disk under a SQLite file
        (next to) full, or what a write that changes nothing met. The write is tried at most
        every WRITE_PROBE_SECONDS, by one caller at a time, and waited for at most
        PROBE_WAIT_SECONDS: behind a long transaction (a study's import) health answers with
        what the last probe found rather than waiting, and a database busy is not unwritable."""
        path = sqlite_path(self.url)
        if path is not None and free_bytes(path) < LOW_SPACE_BYTES:
            return no_space(path)
        now = time.monotonic()
        if now - self._probed_at >= WRITE_PROBE_SECONDS and self._probing.acquire(blocking=False):
            self._probed_at = now
            probe = threading.Thread(target=self._probe_write, daemon=True)
            probe.start()
            probe.join(PROBE_WAIT_SECONDS)
        return self._write_problem

    def _probe_write(self) -> None:
        """Rewrite, unchanged, the one row every migrated database has: a write that commits
        (so it reaches the disk, or fails as the next real write would) and changes nothing."""
        try:
            with self.write() as s:
                s.execute(text("UPDATE alembic_version SET version_num = version_num"))
            self._write_problem = None
        except StoreError as exc:
            if "locked" not in str(exc).lower():  # busy past the timeout: not a fault
                self._write_problem = str(exc)
        finally:
            self._probing.release()

    # ---- runs ------------------------------------------------------------------------------

    def create_runs(
        self,
        configs: Sequence[RunConfig],
        preset: str | None = None,
        name: str | None = None,
        tags: Sequence[str] = (),
        sweep: dict | None = None,
    ) -> list[int]:
        """Queue one run per config (one transaction: all or nothing); returns their ids."""
        with self.write() as s:
            sweep_id = None
            if sweep is not None:
                row = Sweep(
                    name=name or preset or "sweep",
                    preset=preset,
                    base_config=sweep["base_config"],
                    grid=sweep["grid"],
                    seeds=sweep["seeds"],
                )
                s.add(row)
                s.flush()
                sweep_id = row.id
            runs = [
                Run(
                    name=member_name(name or preset or "sweep", c, sweep)
                    if sweep is not None
                    else name or preset or "run",
                    status="queued",
                    preset=preset,
                    sweep_id=sweep_id,
                    config=c.model_dump(),
                    seed=c.seed,
                    fusion=c.fusion,
                    dataset=c.dataset,
                    sounds=c.sounds,
                    tags=list(tags),
                    notes="",
                    cancel_requested=False,
                    attempts=0,
                    progress=0.0,
                    update=0,
                    env_steps=0,
                    num_updates=c.num_updates,
                    frames_per_update=c.num_envs * c.rollout_steps,
                )
                for c in configs
            ]
            s.add_all(runs)
            s.flush()
            return [r.id for r in runs]

    def get_run(self, run_id: int) -> Run | None:
        with self.read() as s:
            return s.get(Run, run_id)

    def list_runs(self, status: str | None = None, limit: int | None = None) -> list[Run]:
        with self.read() as s:
            q = select(Run).order_by(Run.id)
            if status:
                q = q.where(Run.status == status)
            if limit:
                q = q.limit(limit)
            return list(s.scalars(q))

    def claim(self, worker_id: str) -> Run | None:
        """Atomically take the oldest queued run; None when the queue is empty."""
        with self.write() as s:
            oldest = (
                select(Run.id)
                .where(Run.status == "queued")
                .order_by(Run.id)
                .limit(1)
                .with_for_update(skip_locked=True)
                .scalar_subquery()
            )
            now = utcnow()
            claimed = s.execute(
                update(Run)
                .where(Run.id == oldest, Run.status == "queued")
                .values(
                    status="running",
                    worker_id=worker_id,
                    heartbeat_at=now,
                    started_at=func.coalesce(Run.started_at, now),
                    attempts=Run.attempts + 1,
                    error=None,
                    phase="starting",
                    eta_seconds=None,
                    stalled_at=None,
                )
                .returning(Run.id)
            ).scalar_one_or_none()
            return None if claimed is None else s.get(Run, claimed)

    def heartbeat(self, run_id: int, worker_id: str, **progress: Any) -> bool:
        """Record that the run is alive (and how far it is, what it is doing: ``phase``); False
        if it is not ours anymore."""
        values: dict[str, Any] = {"heartbeat_at": utcnow()}
        values.update({k: v for k, v in progress.items() if k in PROGRESS_FIELDS})
        if "phase" in values:
            values["phase"] = str(values["phase"])[:120]
        return self._update_owned(run_id, worker_id, values)

    def record_config(
        self, run_id: int, worker_id: str, config: RunConfig, machine: dict | None = None
    ) -> bool:
        """Store the config a run trains with ("auto" fields resolved, e.g. its precision) and
        the machine it trains on; False if the run is not this worker's anymore."""
        values: dict[str, Any] = {"config": config.model_dump()}
        if machine is not None:
            values["machine"] = machine
        return self._update_owned(run_id, worker_id, values)

    def _update_owned(self, run_id: int, worker_id: str, values: dict[str, Any]) -> bool:
        """Write ``values`` to a run that ``worker_id`` is running; False if it is not."""
        with self.write() as s:
            result = s.execute(
                update(Run)
                .where(Run.id == run_id, Run.worker_id == worker_id, Run.status == "running")
                .values(**values)
            )
            return result.rowcount == 1

    def set_meta(
        self, run_id: int, tags: Sequence[str] | None = None, notes: str | None = None
    ) -> bool:
        """Change a run's tags and/or notes; False if there is no such run."""
        with self.write() as s:
            run = s.get(Run, run_id)
            if run is None:
                return False
            if tags is not None:
                run.tags = list(dict.fromkeys(tags))  # unique, in the order given
            if notes is not None:
                run.notes = notes
            return True

    def resume(self, run_id: int, overrides: dict[str, Any] | None = None) -> Run:
        """Put a failed or cancelled run back in the queue; its next worker resumes it from its
        latest checkpoint, with ``overrides`` of its config (trainer.config.RESUMABLE: e.g. a
        smaller lr after it diverged). KeyError if there is no such run, RunStateError for
        other states, ConfigError for overrides a resume cannot take."""
        with self.write() as s:
            run = s.get(Run, run_id)
            if run is None:
                raise KeyError(run_id)
            if run.status not in ("failed", "cancelled"):
                raise RunStateError(
                    f"run {run_id} is {run.status}: only failed or cancelled runs resume"
                )
            if run.source != "worker":
                how = "logged by a script" if run.source == "client" else "imported"
                raise RunStateError(
                    f"run {run_id} was {how} ({run.source}): it was trained elsewhere, and only "
                    "runs trained here resume"
                )
            if run.bundle_id is not None and run.run_dir is None:
                raise RunStateError(
                    f"run {run_id} was imported from a result bundle: it has no checkpoint to "
                    "resume from (train it again with `avnav submit`)"
                )
            if overrides:
                run.config = resumed_config(run.config, overrides)
            run.status, run.error, run.finished_at = "queued", None, None
            run.cancel_requested, run.worker_id, run.attempts = False, None, 0
            return run

    def set_archived(self, run_id: int, archived: bool) -> Run:
        """Hide a run from lists (or show it again); nothing it logged is touched."""
        with self.write() as s:
            run = s.get(Run, run_id)
            if run is None:
                raise KeyError(run_id)
            run.archived_at = utcnow() if archived else None
            return run

    def delete(self, run_id: int) -> str | None:
        """Delete a run that is not training, with its points, rollups, episodes and
        checkpoint rows; returns its run folder (the caller removes it)."""
        with self.write() as s:
            run = s.get(Run, run_id)
            if run is None:
                raise KeyError(run_id)
            if run.status in ("queued", "running"):
                raise RunStateError(f"run {run_id} is {run.status}: cancel it before deleting it")
            folder = run.run_dir
            for table in (MetricPoint, MetricRollup, Episode, Checkpoint, FloorPlan):
                s.execute(delete(table).where(table.run_id == run_id))
            s.execute(  # its events too: SQLite may give its id to a new run
                delete(Notification).where(
                    Notification.subject == "run", Notification.subject_id == run_id
                )
            )
            s.delete(run)
            return folder

    def set_paths(self, run_id: int, run_dir: str, recording: str) -> None:
        with self.write() as s:
            s.execute(
                update(Run)
                .where(Run.id == run_id)
                .values(run_dir=run_dir, recording_path=recording)
            )

    def finish(self, run_id: int, status: str, error: str | None = None, **progress: Any) -> None:
        """End a run's attempt: finished / failed / cancelled, or queued to be picked up again."""
        values: dict[str, Any] = {"status": status, "error": error, "worker_id": None}
        values.update(NOT_RUNNING)
        if status in ("finished", "failed", "cancelled"):
            values["finished_at"] = utcnow()
        values.update({k: v for k, v in progress.items() if k in FINISH_FIELDS})
        with self.write() as s:
            s.execute(update(Run).where(Run.id == run_id).values(**values))
            if status in notices.EVENTS:  # recorded with the end itself, or not at all
                run = s.get(Run, run_id, populate_existing=True)
                if run is not None:
                    notices.record_run(s, run, status, run.finished_at)

    # ---- stalls (backend/stalls.py decides; the run's own worker writes) ---------------

    def mark_stalled(self, run_id: int, owner: str, since: datetime, quiet_s: float) -> bool:
        """Mark ``owner``'s running run stalled since ``since`` (when it last moved) and record
        the event; False if it is not ``owner``'s, or is marked already."""
        with self.write() as s:
            marked = s.execute(
                update(Run)
                .where(Run.id == run_id, Run.worker_id == owner, Run.status == "running")
                .where(Run.stalled_at.is_(None))
                .values(stalled_at=since)
            ).rowcount
            if marked:
                run = s.get(Run, run_id, populate_existing=True)
                notices.record_run(s, run, "stalled", since, quiet_s)
            return marked == 1

    def clear_stalled(self, run_id: int, owner: str) -> bool:
        """The run moves again: no longer stalled."""
        return self._update_owned(run_id, owner, {"stalled_at": None})

    def stalled_runs(self) -> list[Run]:
        with self.read() as s:
            q = select(Run).where(Run.status == "running", Run.stalled_at.is_not(None))
            return list(s.scalars(q.order_by(Run.id)))

    def requeue_stale(self, timeout_s: float) -> list[int]:
        """Put back in the queue the running runs whose heartbeat is older than ``timeout_s``."""
        cutoff = utcnow() - timedelta(seconds=timeout_s)
        return self._requeue(Run.heartbeat_at < cutoff)

    def requeue_worker(self, worker_prefix: str) -> list[int]:
        """Put back in the queue, now, the running runs of a worker known to be dead (its
        process exited): every claim it made has an owner id starting with ``worker_prefix``."""
        return self._requeue(Run.worker_id.startswith(worker_prefix, autoescape=True))

    def _requeue(self, which) -> list[int]:
        # Only runs a worker trains: a script's run (source client) is failed when its script
        # goes quiet (ingest.fail_stale); no worker could train it.
        which = and_(which, Run.source == "worker")
        with self.write() as s:
            # A cancelled run whose worker died stays cancelled: it must not train again.
            s.execute(
                update(Run)
                .where(Run.status == "running", which, Run.cancel_requested)
                .values(status="cancelled", worker_id=None, finished_at=utcnow(), **NOT_RUNNING)
            )
            return list(
                s.scalars(
                    update(Run)
                    .where(Run.status == "running", which)
                    .values(status="queued", worker_id=None, **NOT_RUNNING)
                    .returning(Run.id)
                )
            )

    def request_cancel(self, run_id: int) -> str:
        """Cancel a queued run now, or ask its worker to stop a running one; the new status."""
        with self.write() as s:
            run = s.get(Run, run_id)
            if run is None:
                raise KeyError(run_id)
            if run.status == "queued":
                run.status, run.finished_at = "cancelled", utcnow()
            elif run.status == "running":
                run.cancel_requested = True
            return run.status

    def cancel_requested(self, run_id: int) -> bool:
        with self.read() as s:
            return bool(s.scalar(select(Run.cancel_requested).where(Run.id == run_id)))

    # ---- workers ---------------------------------------------------------------------------

    def worker_alive(self, worker_id: str, max_parallel: int, executor: str = "local") -> None:
        """Record (or refresh) a worker's heartbeat."""
        host, pid = socket.gethostname(), os.getpid()
        with self.write() as s:
            row = s.get(Worker, worker_id)
            if row is None:
                s.add(Worker(id=worker_id, host=host, pid=pid, max_parallel=max_parallel,
                             executor=executor))  # fmt: skip
            else:
                row.heartbeat_at = utcnow()

    def worker_gone(self, worker_id: str) -> None:
        with self.write() as s:
            s.execute(delete(Worker).where(Worker.id == worker_id))

    def active_workers(self, timeout_s: float) -> list[Worker]:
        """Workers whose heartbeat is younger than ``timeout_s``."""
        cutoff = utcnow() - timedelta(seconds=timeout_s)
        with self.read() as s:
            return list(s.scalars(select(Worker).where(Worker.heartbeat_at >= cutoff)))

    # ---- series and records ----------------------------------------------------------------

    @staticmethod
    def _check_owner(s: Session, run_id: int, owner: str | None) -> None:
        """Inside a write transaction: refuse to write for a run another attempt now owns."""
        if owner is None:
            return
        current = s.execute(
            select(Run.worker_id, Run.status).where(Run.id == run_id).with_for_update()
        ).one_or_none()
        if current is None or current[0] != owner or current[1] != "running":
            raise RunLost(f"run {run_id} is no longer owned by {owner}")

    def add_points(
        self, run_id: int, rows: Sequence[tuple[int, int, str, float]], owner: str | None = None
    ) -> None:
        """Bulk insert (update, env_steps, key, value) rows (only while ``owner`` holds the run)."""
        if not rows:
            return
        now = time.time()
        with self.write() as s:
            self._check_owner(s, run_id, owner)
            _insert_points(s, run_id, rows, now)
            rollups.after_insert(s, run_id, rows)

    def add_episodes(self, run_id: int, rows: Sequence[dict], owner: str | None = None) -> None:
        if not rows:
            return
        with self.write() as s:
            self._check_owner(s, run_id, owner)
            _insert_episodes(s, run_id, rows)

    def add_checkpoint(
        self,
        run_id: int,
        update_: int,
        env_steps: int,
        path: str,
        metrics: dict,
        owner: str | None = None,
    ) -> None:
        with self.write() as s:
            self._check_owner(s, run_id, owner)
            # One row per update: a checkpoint saved again (a stop during its evaluation, then
            # the evaluation redone on resume) replaces the earlier row.
            s.execute(
                delete(Checkpoint).where(Checkpoint.run_id == run_id, Checkpoint.update == update_)
            )
            s.add(
                Checkpoint(
                    run_id=run_id, update=update_, env_steps=env_steps, path=path, metrics=metrics
                )
            )
            if "val/spl" in metrics:
                run = s.get(Run, run_id)
                if run.best_val_spl is None or metrics["val/spl"] > run.best_val_spl:
                    run.best_val_spl = metrics["val/spl"]
                    run.best_val_sr = metrics.get("val/sr")
                    run.best_val_sna = metrics.get("val/sna")

    def latest_checkpoint(self, run_id: int) -> Checkpoint | None:
        with self.read() as s:
            return s.scalars(
                select(Checkpoint)
                .where(Checkpoint.run_id == run_id)
                .order_by(Checkpoint.update.desc())
                .limit(1)
            ).first()

    def truncate_after(self, run_id: int, update_: int, owner: str | None = None) -> None:
        """Forget what a run logged after ``update_`` (a resume from that checkpoint)."""
        with self.write() as s:
            self._check_owner(s, run_id, owner)
            for table in (MetricPoint, Episode, Checkpoint):
                s.execute(delete(table).where(table.run_id == run_id, table.update > update_))
            rollups.after_truncate(s, run_id, update_)
            run = s.get(Run, run_id)
            best = s.execute(
                select(Checkpoint.metrics).where(Checkpoint.run_id == run_id)
            ).scalars()
            spl = [m for m in best if "val/spl" in m]
            top = max(spl, key=lambda m: m["val/spl"]) if spl else {}
            run.best_val_spl, run.best_val_sr, run.best_val_sna = (
                top.get("val/spl"),
                top.get("val/sr"),
                top.get("val/sna"),
            )

    def series(self, run_id: int, key: str) -> list[tuple[int, int, float]]:
        """(update, env_steps, value) of one metric, in update order."""
        with self.read() as s:
            rows = s.execute(
                select(MetricPoint.update, MetricPoint.env_steps, MetricPoint.value)
                .where(MetricPoint.run_id == run_id, MetricPoint.key == key)
                .order_by(MetricPoint.update)
            )
            return [tuple(r) for r in rows]

    def episodes(self, run_id: int, kind: str | None = None) -> list[Episode]:
        with self.read() as s:
            q = select(Episode).where(Episode.run_id == run_id).order_by(Episode.id)
            if kind:
                q = q.where(Episode.kind == kind)
            return list(s.scalars(q))

    def eval_scores(
        self, run_id: int, split: str, blank: str | None = None, blank_mode: str | None = None
    ) -> list:
        """A run's evaluation scores on ``split`` (rows with episode_id, draw,
        checkpoint_update, blank_mode, spl, success, sna, softspl and the update it was logged
        at), for one probe (``blank``; None: the normal evaluation) and, if given, one
        ``blank_mode``. Only these columns:
        loading whole episodes decoded every trajectory's JSON, most of a results table's
        time (a study run holds 9,000 evaluated episodes)."""
        q = _scored(select(*(getattr(Episode, c) for c in SCORE_COLUMNS)), run_id, split, blank,
                    blank_mode).order_by(Episode.id)  # fmt: skip
        with self.read() as s:
            # Core rows, not ORM ones: a tenth of the cost of loading a study run's 9,000.
            return list(s.connection().execute(q))

    def episode_stamps(self, run_ids: Sequence[int]) -> dict[int, tuple[int, int]]:
        """Per run, how many episodes it has and the newest one's id: it changes whenever
        they do (episodes are only added or deleted), so a score computed from them can be
        kept until it does (aggregate.run_results). One query, on the run index alone."""
        q = (
            select(Episode.run_id, func.count(), func.max(Episode.id))
            .where(Episode.run_id.in_(list(run_ids)))
            .group_by(Episode.run_id)
        )
        with self.read() as s:
            found = {int(r): (int(n), int(m)) for r, n, m in s.execute(q)}
        return {r: found.get(r, (0, 0)) for r in run_ids}


def _scored(q, run_id: int, split: str, blank: str | None, blank_mode: str | None):
    """``q`` restricted to a run's evaluation episodes on ``split`` for one probe (``blank``;
    None: the normal evaluation) and, if given, one ``blank_mode``."""
    q = q.where(Episode.run_id == run_id, Episode.kind == "eval", Episode.split == split)
    q = q.where(Episode.blank.is_(None) if blank is None else Episode.blank == blank)
    if blank is not None and blank_mode is not None:
        q = q.where(Episode.blank_mode == blank_mode)
    return q
