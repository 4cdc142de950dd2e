"""Events worth telling someone about: a run or a whole sweep that finished, failed or stalled.

Each is one row of the ``notifications`` table, written in the same transaction as the state
change it reports (a run's ``finish``, a stall's mark), so it is recorded if and only if the
change is. Its key (subject, subject id, event, occurrence) is unique, the occurrence being the
event's own time in ms (the run's ``finished_at``, its ``stalled_at``): an event seen twice,
by two workers or by a retried write, is one row, and ``INSERT ... ON CONFLICT DO NOTHING``
makes the first writer its only one, on SQLite and Postgres alike. The dashboard streams the
rows to open browsers (api/routers/notifications.py); the worker's notifier delivers them to
AVNAV_NOTIFY (notify.py). The message is built here, once: every channel says the same.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from .models import Notification, Run, Sweep, utcnow

EVENTS = ("finished", "failed", "stalled")
ENDED = ("finished", "failed", "cancelled")


def occurrence(at: datetime) -> int:
    """An event's time as its key's occurrence: whole ms since the epoch (naive UTC)."""
    return round((at - datetime(1970, 1, 1)).total_seconds() * 1000)


def _first_line(text: str | None, most: int = 200) -> str | None:
    if not text:
        return None
    lines = [line for line in text.strip().splitlines() if line.strip()]
    # A traceback's last line says what it was; a one-line fault is its first.
    line = lines[-1] if lines and lines[0].startswith("Traceback") else (lines or [""])[0]
    return line[:most] or None


def _spl(value: float | None) -> str:
    return "no val SPL yet" if value is None else f"best val SPL {value:.3f}"


def run_message(run: Run, event: str, at: datetime, quiet_s: float | None = None) -> dict:
    """What every channel says about ``event`` of ``run`` (the documented webhook body)."""
    body: dict[str, Any] = {
        "subject": "run",
        "event": event,
        "run_id": run.id,
        "name": run.name,
        "sweep_id": run.sweep_id,
        "status": run.status,
        "update": run.update,
        "num_updates": run.num_updates,
        "best_val_spl": run.best_val_spl,
        "error": _first_line(run.error) if event == "failed" else None,
        "at": at.isoformat() + "Z",
        "path": f"/#/run/{run.id}",
    }
    what = {
        "finished": "finished",
        "failed": f"failed ({body['error']})" if body["error"] else "failed",
        "stalled": f"stalled at update {run.update}"
        + (f" (no progress for {quiet_s:.0f} s)" if quiet_s is not None else ""),
    }[event]
    body["text"] = f"Run {run.id} '{run.name}' {what}; {_spl(run.best_val_spl)}"
    return body


def _insert(s: Session, subject: str, subject_id: int, event: str, at: datetime, payload: dict):
    """The event's row, unless it is recorded already (then nothing: the first one stands)."""
    values = {
        "subject": subject,
        "subject_id": subject_id,
        "event": event,
        "occurrence": occurrence(at),
        "payload": payload,
        "created_at": utcnow(),
        "next_at": utcnow(),
        "done": [],
        "tries": 0,
    }
    dialect = s.get_bind().dialect.name
    insert = postgresql.insert if dialect == "postgresql" else sqlite.insert
    s.execute(
        insert(Notification)
        .values(**values)
        .on_conflict_do_nothing(index_elements=["subject", "subject_id", "event", "occurrence"])
    )


def record_run(s: Session, run: Run, event: str, at: datetime, quiet_s: float | None = None):
    """Inside the transaction that made the change: the run's event, and, for an end, its
    sweep's once every member of the sweep has ended."""
    if event not in EVENTS:
        raise ValueError(f"event {event!r}: not one of {', '.join(EVENTS)}")
    _insert(s, "run", run.id, event, at, run_message(run, event, at, quiet_s))
    if event != "stalled" and run.sweep_id is not None:
        _record_sweep_end(s, run.sweep_id)


def _record_sweep_end(s: Session, sweep_id: int) -> None:
    # The sweep's row locked first (Postgres): two members ending at once on two workers are
    # taken one after the other, so the second sees the first ended and the sweep's end is
    # recorded once, never missed (SQLite's write lock already orders them).
    sweep = s.execute(select(Sweep).where(Sweep.id == sweep_id).with_for_update()).scalar_one()
    s.flush()
    rows = s.execute(
        select(Run.status, func.count(), func.max(Run.finished_at), func.max(Run.best_val_spl))
        .where(Run.sweep_id == sweep_id)
        .group_by(Run.status)
    ).all()
    counts = {status: n for status, n, _, _ in rows}
    if any(status not in ENDED for status in counts):
        return
    ended_at = max(at for _, _, at, _ in rows if at is not None)
    spl = [v for *_, v in rows if v is not None]
    best = max(spl) if spl else None
    failed = counts.get("failed", 0)
    event = "failed" if failed else "finished"
    total = sum(counts.values())
    what = f"{failed} of {total} runs failed" if failed else f"all {total} runs ended"
    payload = {
        "subject": "sweep",
        "event": event,
        "run_id": None,
        "sweep_id": sweep.id,
        "name": sweep.name,
        "status": event,
        "runs": total,
        "finished": counts.get("finished", 0),
        "failed": failed,
        "cancelled": counts.get("cancelled", 0),
        "best_val_spl": best,
        "at": ended_at.isoformat() + "Z",
        "path": "/#/runs?group=sweep",
        "text": f"Sweep {sweep.id} '{sweep.name}' {event}: {what}; {_spl(best)}",
    }
    _insert(s, "sweep", sweep.id, event, ended_at, payload)


def after(s: Session, after_id: int, limit: int = 50) -> list[Notification]:
    """Events newer than id ``after_id``, oldest first."""
    q = select(Notification).where(Notification.id > after_id).order_by(Notification.id)
    return list(s.scalars(q.limit(limit)))


def last_id(s: Session) -> int:
    return s.scalar(select(func.coalesce(func.max(Notification.id), 0))) or 0


def delivery(row: Notification, configured: bool) -> str:
    """How far a row's delivery to AVNAV_NOTIFY got: off (none configured where it was read),
    pending, delivered, undelivered (given up after its tries)."""
    if row.delivered_at is not None:
        return "delivered"
    if row.given_up_at is not None:
        return "undelivered"
    return "pending" if configured else "off"
