"""Read-side queries for the API: run lists, downsampled series, episodes, stream cursors.

Writers live in store.py; everything here is one short read transaction.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import numpy as np
from sqlalchemy import String, cast, func, or_, select

from .models import Checkpoint, Episode, FloorPlan, MetricPoint, MetricRollup, Run
from .rollups import LEVELS
from .store import Store

SORTABLE = (
    "id", "name", "status", "created_at", "progress", "fps", "seed", "fusion", "dataset",
    "best_val_spl", "best_val_sr", "best_val_sna",
)  # fmt: skip
TERMINAL = ("finished", "failed", "cancelled")


@dataclass
class RunFilter:
    status: str | None = None
    preset: str | None = None
    fusion: str | None = None
    tag: str | None = None
    sweep_id: int | None = None
    q: str | None = None  # text search over name, preset, dataset and notes
    archived: bool = False  # True: only the archived runs; False: only the others
    source: str | None = None  # worker, client, tensorboard, soundspaces


def _equal(*pairs) -> list:
    """``column == value`` for every (column, value) whose value was given."""
    return [column == value for column, value in pairs if value is not None]


def _like(text: str) -> str:
    escaped = text.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
    return f"%{escaped}%"


def list_runs(
    store: Store,
    where: RunFilter,
    sort: str = "-id",
    limit: int = 50,
    offset: int = 0,
    with_config: bool = False,
) -> tuple[int, list]:
    """(total matching, one page of runs as rows with the columns of ``Run``; the config only
    when asked, as it is most of a row)."""
    desc = sort.startswith("-")
    field = sort.removeprefix("-")
    if field not in SORTABLE:
        raise ValueError(f"sort: {field!r} is not one of {', '.join(SORTABLE)}")
    conditions = _equal(
        (Run.status, where.status),
        (Run.preset, where.preset),
        (Run.fusion, where.fusion),
        (Run.sweep_id, where.sweep_id),
        (Run.source, where.source),
    )
    conditions.append(Run.archived_at.is_not(None) if where.archived else Run.archived_at.is_(None))
    if where.tag:
        # Tags are a JSON list; its text holds each tag as json.dumps writes it (quoted, non-ASCII
        # escaped: "r\u00e9seau"), on SQLite and Postgres alike.
        conditions.append(cast(Run.tags, String).like(_like(json.dumps(where.tag)), escape="\\"))
    if where.q:
        pattern = _like(where.q.lower())
        conditions.append(
            or_(
                *(
                    func.lower(c).like(pattern, escape="\\")
                    for c in (Run.name, Run.preset, Run.dataset, Run.notes)
                )
            )
        )
    order = getattr(Run, field)
    order = order.desc() if desc else order.asc()
    # Columns, not ORM objects: hydrating 1,000 runs would cost more than the query.
    skip = ("error",) if with_config else ("error", "config")
    columns = [c for c in Run.__table__.c if c.name not in skip]
    with store.read() as s:
        total = s.scalar(select(func.count()).select_from(Run).where(*conditions))
        page = s.execute(
            select(*columns).where(*conditions).order_by(order, Run.id).limit(limit).offset(offset)
        )
        return int(total or 0), list(page)


def metric_keys(store: Store, run_id: int) -> list[str]:
    return metric_keys_of(store, [run_id])


def metric_keys_of(store: Store, run_ids: list[int]) -> list[str]:
    """The metric keys any of ``run_ids`` has logged, sorted."""
    with store.read() as s:
        query = select(MetricPoint.key).where(MetricPoint.run_id.in_(run_ids)).distinct()
        return sorted(s.scalars(query))


RAW_POINTS = 65_536  # up to this many points in range, downsample from the points themselves


def series(
    store: Store,
    run_id: int,
    key: str,
    axis: str = "update",
    start: float | None = None,
    end: float | None = None,
    max_points: int = 2000,
) -> dict[str, Any]:
    """One metric along ``axis`` within [start, end], at most ``max_points`` points.

    Short series come back whole. Longer ones are cut into ``max_points // 2`` equal-width
    buckets along the axis; each bucket gives its mean (``y``) and its min and max (``y_min``,
    ``y_max``), so a chart that draws the band keeps every spike of the full series. Long
    ranges are summarised from the 64-update rollups (rollups.py), plus the points of the two
    rollups the range cuts, so the envelope is exact.
    """
    x = MetricPoint.update if axis == "update" else MetricPoint.env_steps
    r_lo, r_hi = (
        (MetricRollup.upd_lo, MetricRollup.upd_hi)
        if axis == "update"
        else (MetricRollup.env_lo, MetricRollup.env_hi)
    )
    where = [MetricPoint.run_id == run_id, MetricPoint.key == key]
    r_where = [MetricRollup.run_id == run_id, MetricRollup.key == key]
    if start is not None:
        where.append(x >= start)
        r_where.append(r_hi >= start)
    if end is not None:
        where.append(x <= end)
        r_where.append(r_lo <= end)
    out: dict[str, Any] = {"key": key, "axis": axis, "downsampled": False}
    with store.read() as s:
        coarse = MetricRollup.level == LEVELS[-1]
        estimate = s.scalar(
            select(func.coalesce(func.sum(MetricRollup.n), 0)).where(*r_where, coarse)
        )
        if estimate <= RAW_POINTS:
            rows = s.execute(select(x, MetricPoint.value).where(*where).order_by(x)).all()
            xs = np.array([r[0] for r in rows], dtype=np.float64)
            ys = np.array([r[1] for r in rows], dtype=np.float64)
            out["count"] = len(rows)
            if len(rows) <= max_points:
                return out | {"x": xs.tolist(), "y": ys.tolist(), "y_min": ys.tolist(),
                              "y_max": ys.tolist()}  # fmt: skip
            parts = (xs, xs, ys, ys, ys, np.ones_like(ys))
        else:
            buckets = max(1, max_points // 2)
            # The coarsest level that still gives half the buckets asked for (or the finest).
            level = next((lv for lv in LEVELS[::-1] if estimate / lv >= buckets / 2), LEVELS[0])
            columns = (r_lo, r_hi, MetricRollup.vmin, MetricRollup.vmax, MetricRollup.vsum,
                       MetricRollup.n, MetricRollup.upd_lo, MetricRollup.upd_hi)  # fmt: skip
            # Core, not the ORM session: several times less work per row.
            rollups = (
                s.connection()
                .execute(
                    select(*columns)
                    .where(*r_where, MetricRollup.level == level)
                    .order_by(MetricRollup.bucket)
                )
                .fetchall()
            )
            inside, cut = [], []  # cut: the (at most two) rollups the range ends fall in
            for r in rollups:
                whole = (start is None or r[0] >= start) and (end is None or r[1] <= end)
                (inside if whole else cut).append(r)
            edge = []
            for r in cut:
                edge += s.execute(
                    select(x, MetricPoint.value).where(
                        *where, MetricPoint.update.between(r[6], r[7])
                    )
                ).all()
            a = np.array([r[:6] for r in inside], dtype=np.float64).reshape(-1, 6)
            e = np.array(edge, dtype=np.float64).reshape(-1, 2)
            parts = tuple(
                np.concatenate([a[:, i], e[:, j]])
                for i, j in ((0, 0), (1, 0), (2, 1), (3, 1), (4, 1))
            ) + (np.concatenate([a[:, 5], np.ones(len(e))]),)
            out["count"] = int(parts[5].sum())
    return out | {"downsampled": True, **_buckets(*parts, max(1, max_points // 2))}


def _buckets(x_lo, x_hi, vmin, vmax, vsum, n, buckets: int) -> dict[str, list[float]]:
    """Merge (x range, min, max, sum, count) pieces into equal-width buckets along x."""
    lo, hi = float(x_lo.min()), float(x_hi.max())
    mid = (x_lo + x_hi) / 2
    idx = np.minimum(((mid - lo) * buckets // (hi - lo + 1)).astype(np.int64), buckets - 1)
    first = np.full(buckets, np.inf)
    last = np.full(buckets, -np.inf)
    bmin = np.full(buckets, np.inf)
    bmax = np.full(buckets, -np.inf)
    bsum = np.zeros(buckets)
    bn = np.zeros(buckets)
    np.minimum.at(first, idx, x_lo)
    np.maximum.at(last, idx, x_hi)
    np.minimum.at(bmin, idx, vmin)
    np.maximum.at(bmax, idx, vmax)
    np.add.at(bsum, idx, vsum)
    np.add.at(bn, idx, n)
    used = bn > 0
    return {
        "x": ((first[used] + last[used]) / 2).tolist(),
        "y": (bsum[used] / bn[used]).tolist(),
        "y_min": bmin[used].tolist(),
        "y_max": bmax[used].tolist(),
    }


def checkpoints(store: Store, run_id: int) -> list[Checkpoint]:
    with store.read() as s:
        q = select(Checkpoint).where(Checkpoint.run_id == run_id).order_by(Checkpoint.update)
        return list(s.scalars(q))


@dataclass
class EpisodeFilter:
    kind: str | None = None  # "eval" | "train"
    split: str | None = None
    sounds: str | None = None
    checkpoint: int | None = None
    blank: str | None = None  # "none" for the unprobed episodes
    episode_id: str | None = None


def _episode_conditions(where: EpisodeFilter) -> list:
    conditions = _equal(
        (Episode.kind, where.kind),
        (Episode.split, where.split),
        (Episode.sounds, where.sounds),
        (Episode.checkpoint_update, where.checkpoint),
        (Episode.episode_id, where.episode_id),
    )
    if where.blank == "none":
        conditions.append(Episode.blank.is_(None))
    elif where.blank is not None:
        conditions.append(Episode.blank == where.blank)
    return conditions


def episodes(
    store: Store,
    run_id: int,
    where: EpisodeFilter,
    limit: int = 100,
    offset: int = 0,
    newest_first: bool = False,
) -> tuple[int, list[Episode]]:
    """A page of the run's episodes in the order it logged them, or ``newest_first``: those
    logged at the latest update first (a long run's latest val check, or its result, on the
    first page instead of its first, worst check), each evaluation's rows in their order."""
    conditions = [Episode.run_id == run_id, *_episode_conditions(where)]
    order = (Episode.update.desc(), Episode.id) if newest_first else (Episode.id,)
    with store.read() as s:
        total = s.scalar(select(func.count()).select_from(Episode).where(*conditions))
        page = s.scalars(
            select(Episode).where(*conditions).order_by(*order).limit(limit).offset(offset)
        )
        return int(total or 0), list(page)


def episode(store: Store, run_id: int, row_id: int) -> Episode | None:
    with store.read() as s:
        row = s.get(Episode, row_id)
        return row if row is not None and row.run_id == run_id else None


def same_episode(
    store: Store, run_ids: list[int], episode_id: str, split: str, sounds: str
) -> dict[int, Episode | None]:
    """The episode ``episode_id`` as each run last evaluated it (unprobed, latest checkpoint,
    its first draw: every run's draw 0 samples with the same seed)."""
    out: dict[int, Episode | None] = {}
    with store.read() as s:
        for run_id in run_ids:
            out[run_id] = s.scalars(
                select(Episode)
                .where(
                    Episode.run_id == run_id,
                    Episode.kind == "eval",
                    Episode.blank.is_(None),
                    Episode.split == split,
                    Episode.sounds == sounds,
                    Episode.episode_id == episode_id,
                )
                .order_by(Episode.checkpoint_update.desc(), Episode.draw, Episode.id.desc())
                .limit(1)
            ).first()
    return out


# ---- live streams -------------------------------------------------------------------------


def points_after(
    store: Store, run_id: int, after: int, keys: list[str] | None = None, limit: int = 5000
) -> list[tuple]:
    """(id, key, update, env_steps, value) of the points newer than id ``after``."""
    where = [MetricPoint.run_id == run_id, MetricPoint.id > after]
    if keys is not None:
        where.append(MetricPoint.key.in_(keys))
    with store.read() as s:
        rows = s.execute(
            select(
                MetricPoint.id,
                MetricPoint.key,
                MetricPoint.update,
                MetricPoint.env_steps,
                MetricPoint.value,
            )
            .where(*where)
            .order_by(MetricPoint.id)
            .limit(limit)
        )
        return [tuple(r) for r in rows]


def last_point_id(store: Store) -> int:
    """The newest point id of all runs: a stream cursor after everything committed so far.

    (The max over one run's points would scan all of them: ids are not in its index.)
    """
    with store.read() as s:
        return int(s.scalar(select(func.max(MetricPoint.id))) or 0)


def last_episode_id(store: Store) -> int:
    with store.read() as s:
        return int(s.scalar(select(func.max(Episode.id))) or 0)


def episodes_after(
    store: Store, run_id: int, after: int, kind: str | None = None, limit: int = 200
) -> list[Episode]:
    where = [Episode.run_id == run_id, Episode.id > after]
    if kind is not None:
        where.append(Episode.kind == kind)
    with store.read() as s:
        q = select(Episode).where(*where).order_by(Episode.id).limit(limit)
        return list(s.scalars(q))


STATE_FIELDS = (
    "status", "progress", "update", "env_steps", "fps", "best_val_spl", "best_val_sr",
    "best_val_sna", "num_updates", "phase", "eta_seconds", "stalled_at",
)  # fmt: skip


def run_states(store: Store, stopped: tuple | None = None) -> tuple[tuple, dict[int, tuple], bool]:
    """What the run list shows live, per run (STATE_FIELDS): (the stopped runs' fingerprint,
    states, whether they are all runs' or only those of runs not stopped).

    A stopped run's state no longer changes, so a poller that knows them passes the
    fingerprint it last got (``stopped``): while it is the same, only the runs that can
    change are read, a few rows instead of every run a lab ever trained. Every write that
    stops a run, changes a stopped one (a second ``finish``) or adds or removes one (import,
    delete, resume) changes the fingerprint: the number of stopped runs, the sum of their
    ids (a delete and an import in one poll) and their newest ``finished_at``."""
    fields = [Run.id, *(getattr(Run, f) for f in STATE_FIELDS)]
    stopped_runs = Run.status.in_(TERMINAL)
    with store.read() as s:
        fingerprint = tuple(
            s.execute(
                select(
                    func.count(), func.coalesce(func.sum(Run.id), 0), func.max(Run.finished_at)
                ).where(stopped_runs)
            ).one()
        )
        whole = fingerprint != stopped
        rows = s.execute(select(*fields) if whole else select(*fields).where(~stopped_runs))
        return fingerprint, {r[0]: tuple(r[1:]) for r in rows}, whole


def eta_seconds(status: str, stored: float | None) -> float | None:
    """The seconds a run has left, as its trainer last measured them (trainer/time_left.py:
    training, val checks and the final evaluation); None unless it is running. The one place
    every ETA the API sends comes from."""
    return stored if status == "running" else None


def state_row(run_id: int, state: tuple) -> dict[str, Any]:
    """A run list stream row, with the ETA of a running run."""
    row = {"id": run_id, **dict(zip(STATE_FIELDS, state, strict=True))}
    return row | {
        "eta_seconds": eta_seconds(row["status"], row["eta_seconds"]),
        "stalled_at": iso_utc(row["stalled_at"]),
    }


def iso_utc(value: datetime | None) -> str | None:
    """A stored time (UTC without its offset) as the API sends it."""
    return None if value is None else value.replace(tzinfo=UTC).isoformat()


def floor_plan(store: Store, run_id: int, scene_id: str) -> dict | None:
    """The floor plan a run trained elsewhere sent for one of its scenes (None: it sent none)."""
    with store.read() as s:
        row = s.get(FloorPlan, (run_id, scene_id))
        return None if row is None else row.plan
