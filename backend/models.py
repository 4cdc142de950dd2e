"""The experiment store's schema (SQLAlchemy 2 typed ORM). Migrations live in migrations/."""

from __future__ import annotations

import dataclasses
from datetime import UTC, datetime
from typing import Any, get_args, get_origin

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, MappedColumn, mapped_column

from trainer.tracking import stored_fields


def utcnow() -> datetime:
    return datetime.now(UTC).replace(tzinfo=None)


class Base(DeclarativeBase):
    pass


class Sweep(Base):
    __tablename__ = "sweeps"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    preset: Mapped[str | None] = mapped_column(String(100))
    base_config: Mapped[dict] = mapped_column(JSON)
    grid: Mapped[dict] = mapped_column(JSON)  # field -> list of values
    seeds: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Run(Base):
    __tablename__ = "runs"

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    status: Mapped[str] = mapped_column(String(16), index=True, default="queued")
    preset: Mapped[str | None] = mapped_column(String(100), index=True)
    sweep_id: Mapped[int | None] = mapped_column(ForeignKey("sweeps.id"), index=True)
    config: Mapped[dict] = mapped_column(JSON)
    # Copies of config fields that lists filter and group by.
    seed: Mapped[int] = mapped_column(Integer)
    fusion: Mapped[str] = mapped_column(String(32), index=True)
    dataset: Mapped[str] = mapped_column(String(300))
    sounds: Mapped[str] = mapped_column(String(16))
    tags: Mapped[list] = mapped_column(JSON, default=list)
    notes: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column()
    finished_at: Mapped[datetime | None] = mapped_column()
    heartbeat_at: Mapped[datetime | None] = mapped_column()
    worker_id: Mapped[str | None] = mapped_column(String(200))
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    update: Mapped[int] = mapped_column(Integer, default=0)
    env_steps: Mapped[int] = mapped_column(Integer, default=0)
    fps: Mapped[float | None] = mapped_column(Float)
    error: Mapped[str | None] = mapped_column(Text)
    run_dir: Mapped[str | None] = mapped_column(String(1000))
    recording_path: Mapped[str | None] = mapped_column(String(1000))
    best_val_spl: Mapped[float | None] = mapped_column(Float)
    best_val_sr: Mapped[float | None] = mapped_column(Float)
    best_val_sna: Mapped[float | None] = mapped_column(Float)
    # Copies of the config's length, for progress and ETA in run lists (migration 0004).
    num_updates: Mapped[int] = mapped_column(Integer, default=0, server_default="0")  # (0004)
    frames_per_update: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    # Hidden from run lists, kept with all it logged (migration 0006).
    archived_at: Mapped[datetime | None] = mapped_column(index=True)
    # The run's result bundle (backend/bundles.py), once exported or imported; an imported run
    # has no run folder and nothing to resume (migration 0007).
    bundle_id: Mapped[str | None] = mapped_column(String(32), unique=True, index=True)
    # What a running run is doing now, as its trainer says (migration 0008); None otherwise.
    phase: Mapped[str | None] = mapped_column(String(120))
    # The seconds it has left, as its trainer measures them (trainer/time_left.py, migration
    # 0010): training, val checks and the final evaluation; None otherwise.
    eta_seconds: Mapped[float | None] = mapped_column(Float)
    # The seconds its attempts have trained, each as its own process measured it (heartbeats
    # keep it current; migration 0011): what a finished run took, without the waits between
    # attempts, for the queue's forecast (backend/forecast.py).
    trained_seconds: Mapped[float] = mapped_column(Float, default=0.0, server_default="0")
    # Where the run comes from (SOURCES) and, for one trained elsewhere, the key that finds it
    # again: a client's run key, an imported folder's (migration 0012).
    source: Mapped[str] = mapped_column(
        String(16), index=True, default="worker", server_default="worker"
    )
    external_id: Mapped[str | None] = mapped_column(String(64), unique=True, index=True)
    # The machine its latest attempt trained on: CPU model, flags, cores (migration 0014).
    machine: Mapped[dict | None] = mapped_column(JSON)
    # While a running run is stalled (backend/stalls.py: no new update or phase for longer
    # than its stall limit), the time it last moved; None otherwise (migration 0013).
    stalled_at: Mapped[datetime | None] = mapped_column()


class Worker(Base):
    """A worker process that is (or was) watching the queue; its heartbeat says it is alive."""

    __tablename__ = "workers"

    id: Mapped[str] = mapped_column(String(200), primary_key=True)
    host: Mapped[str] = mapped_column(String(200))
    pid: Mapped[int] = mapped_column(Integer)
    max_parallel: Mapped[int] = mapped_column(Integer)
    executor: Mapped[str] = mapped_column(String(16))
    started_at: Mapped[datetime] = mapped_column(default=utcnow)
    heartbeat_at: Mapped[datetime] = mapped_column(default=utcnow)


class MetricPoint(Base):
    __tablename__ = "metric_points"
    __table_args__ = (
        Index("ix_metric_points_series", "run_id", "key", "update"),
        {"sqlite_autoincrement": True},  # ids are stream cursors: never reused (migration 0003)
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    key: Mapped[str] = mapped_column(String(100))
    update: Mapped[int] = mapped_column(Integer)
    env_steps: Mapped[int] = mapped_column(Integer)
    value: Mapped[float] = mapped_column(Float)
    wall_time: Mapped[float] = mapped_column(Float)


class MetricRollup(Base):
    """min / max / sum / count of one series over updates [L b, L b + L - 1] (rollups.py)."""

    __tablename__ = "metric_rollups"

    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True)
    key: Mapped[str] = mapped_column(String(100), primary_key=True)
    level: Mapped[int] = mapped_column(Integer, primary_key=True)  # L: updates per row
    bucket: Mapped[int] = mapped_column(Integer, primary_key=True)
    upd_lo: Mapped[int] = mapped_column(Integer)
    upd_hi: Mapped[int] = mapped_column(Integer)
    env_lo: Mapped[int] = mapped_column(Integer)
    env_hi: Mapped[int] = mapped_column(Integer)
    vmin: Mapped[float] = mapped_column(Float)
    vmax: Mapped[float] = mapped_column(Float)
    vsum: Mapped[float] = mapped_column(Float)
    n: Mapped[int] = mapped_column(Integer)


def _record_column(hint: Any, spec: dataclasses.Field) -> MappedColumn:
    """The column of one EpisodeRecord field: its type from the annotation (an optional one
    is nullable), a text field's length from its declaration, a default for old rows."""
    nullable = type(None) in get_args(hint)
    inner = next(a for a in get_args(hint) if a is not type(None)) if nullable else hint
    base = get_origin(inner) or inner  # list[list[float]] -> list
    if base is str:
        sql: Any = String(spec.metadata["max_length"])
    else:
        sql = {int: Integer, float: Float, list: JSON}[base]
    if spec.default is dataclasses.MISSING or spec.default is None:
        return mapped_column(sql, nullable=nullable)
    return mapped_column(
        sql, nullable=nullable, default=spec.default, server_default=str(spec.default)
    )


# The record's columns as a declarative mixin (SQLAlchemy copies a mixin's columns into the
# table), so the table cannot drift from trainer.tracking.EpisodeRecord.
EpisodeRecordColumns = type(
    "EpisodeRecordColumns",
    (),
    {name: _record_column(hint, spec) for name, hint, spec in stored_fields()},
)


class Episode(EpisodeRecordColumns, Base):
    """A stored EpisodeRecord, with the run and the update that logged it."""

    __tablename__ = "episodes"
    __table_args__ = (
        Index("ix_episodes_run_checkpoint", "run_id", "checkpoint_update"),
        Index("ix_episodes_compare", "split", "sounds", "episode_id"),
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    kind: Mapped[str] = mapped_column(String(8))  # "eval" or "train"
    update: Mapped[int] = mapped_column(Integer)  # when it was logged
    env_steps: Mapped[int] = mapped_column(Integer)


class Checkpoint(Base):
    __tablename__ = "checkpoints"
    __table_args__ = (Index("ix_checkpoints_run_update", "run_id", "update"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    update: Mapped[int] = mapped_column(Integer)
    env_steps: Mapped[int] = mapped_column(Integer)
    path: Mapped[str] = mapped_column(String(1000))
    metrics: Mapped[dict] = mapped_column(JSON, default=dict)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class FloorPlan(Base):
    """A scene of a run trained elsewhere, seen from above (maps.py's layers of rectangles, made
    from the occupancy grid or image its client sent), for its episodes' top-down maps
    (migration 0012). Our simulator's scenes are drawn from the scene itself."""

    __tablename__ = "floor_plans"

    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True)
    scene_id: Mapped[str] = mapped_column(String(200), primary_key=True)
    plan: Mapped[dict] = mapped_column(JSON)


class Notification(Base):
    """One event of a run or a sweep (finished, failed, stalled) and its delivery to the
    webhooks of AVNAV_NOTIFY (migration 0013). Unique by (subject, subject_id, event,
    occurrence): the occurrence is the event's own time (ms), so an event recorded twice is one
    row; ``claimed_by`` makes one notifier at a time deliver it (backend/notify.py)."""

    __tablename__ = "notifications"
    __table_args__ = (
        UniqueConstraint("subject", "subject_id", "event", "occurrence", name="uq_notification"),
        Index("ix_notifications_pending", "delivered_at", "given_up_at"),
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True)
    subject: Mapped[str] = mapped_column(String(8))  # "run" or "sweep"
    subject_id: Mapped[int] = mapped_column(Integer)
    event: Mapped[str] = mapped_column(String(16))  # finished, failed, stalled
    occurrence: Mapped[int] = mapped_column(BigInteger)
    payload: Mapped[dict] = mapped_column(JSON)  # the message (notices.message)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    tries: Mapped[int] = mapped_column(Integer, default=0, server_default="0")
    next_at: Mapped[datetime] = mapped_column(default=utcnow)  # not retried before
    claimed_by: Mapped[str | None] = mapped_column(String(200))
    claimed_at: Mapped[datetime | None] = mapped_column()
    done: Mapped[list] = mapped_column(JSON, default=list)  # indexes of the targets it reached
    delivered_at: Mapped[datetime | None] = mapped_column()
    given_up_at: Mapped[datetime | None] = mapped_column()
    error: Mapped[str | None] = mapped_column(Text)
