"""Summaries of every metric series per 64 and per 1,024 updates, kept next to the points.

A 1,000,000-point series is 977 rows of 1,024 updates: downsampling it to a chart's 2,000
points reads those instead of the points (~11 ms, where a GROUP BY over the points grows
with them: 230 ms for 100k, docs/BENCHMARKS.md); the 64-update level serves shorter series
and zoomed-in ranges. A write folds its new points into their buckets (an upsert), and a
truncation rebuilds the one bucket per level it cuts from the points, both inside the write's
transaction, so rollups can never disagree with the points.
"""

from __future__ import annotations

from operator import itemgetter

import numpy as np
from sqlalchemy import case, delete, func, insert, literal, select
from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.orm import Session

from .models import MetricPoint, MetricRollup

LEVELS = (64, 1024)  # updates per rollup row, finest first


def _rebuild(s: Session, run_id: int, level: int, where) -> None:
    bucket = MetricPoint.update // level  # SQLAlchemy 2: // is integer division everywhere
    s.execute(
        insert(MetricRollup).from_select(
            [
                "run_id",
                "key",
                "level",
                "bucket",
                "upd_lo",
                "upd_hi",
                "env_lo",
                "env_hi",
                "vmin",
                "vmax",
                "vsum",
                "n",
            ],  # fmt: skip
            select(
                MetricPoint.run_id,
                MetricPoint.key,
                literal(level),
                bucket,
                func.min(MetricPoint.update),
                func.max(MetricPoint.update),
                func.min(MetricPoint.env_steps),
                func.max(MetricPoint.env_steps),
                func.min(MetricPoint.value),
                func.max(MetricPoint.value),
                func.sum(MetricPoint.value),
                func.count(),
            )  # fmt: skip
            .where(MetricPoint.run_id == run_id, where)
            .group_by(MetricPoint.run_id, MetricPoint.key, bucket),
        )
    )


def _merge(rows) -> list[dict]:
    """Rollup rows of the new (update, env_steps, key, value) rows alone, every level
    (grouped in numpy: a flush carries up to ~100k points)."""
    n = len(rows)

    def column(i, dtype):
        return np.fromiter(map(itemgetter(i), rows), dtype, n)

    index: dict[str, int] = {}
    code = np.fromiter((index.setdefault(r[2], len(index)) for r in rows), np.int64, n)
    names = list(index)
    upd, env, val = column(0, np.int64), column(1, np.int64), column(3, np.float64)
    out = []
    for level in LEVELS:
        bucket = upd // level
        order = np.lexsort((bucket, code))
        c, b = code[order], bucket[order]
        starts = np.flatnonzero(np.r_[True, (c[1:] != c[:-1]) | (b[1:] != b[:-1])])
        u, e, v = upd[order], env[order], val[order]
        columns = {
            "upd_lo": np.minimum.reduceat(u, starts),
            "upd_hi": np.maximum.reduceat(u, starts),
            "env_lo": np.minimum.reduceat(e, starts),
            "env_hi": np.maximum.reduceat(e, starts),
            "vmin": np.minimum.reduceat(v, starts),
            "vmax": np.maximum.reduceat(v, starts),
            "vsum": np.add.reduceat(v, starts),
            "n": np.diff(np.r_[starts, len(c)]),
        }
        lists = {name: col.tolist() for name, col in columns.items()}  # Python ints / floats
        for i, (ci, bi) in enumerate(zip(c[starts].tolist(), b[starts].tolist(), strict=True)):
            out.append(
                {"key": names[ci], "level": level, "bucket": bi}
                | {name: col[i] for name, col in lists.items()}
            )
    return out


def _upsert(s: Session):
    """INSERT .. ON CONFLICT DO UPDATE merging into the stored bucket (SQLite and Postgres
    spell it the same way in SQLAlchemy; CASE keeps min/max portable: LEAST is not SQLite)."""
    dialect = s.get_bind().dialect.name
    insert_ = {"sqlite": sqlite_insert, "postgresql": pg_insert}[dialect]
    table = MetricRollup.__table__
    stmt = insert_(table)
    new, old = stmt.excluded, table.c

    def lower(col):
        return case((new[col] < old[col], new[col]), else_=old[col])

    def upper(col):
        return case((new[col] > old[col], new[col]), else_=old[col])

    return stmt.on_conflict_do_update(
        index_elements=["run_id", "key", "level", "bucket"],
        set_={
            "upd_lo": lower("upd_lo"),
            "upd_hi": upper("upd_hi"),
            "env_lo": lower("env_lo"),
            "env_hi": upper("env_hi"),
            "vmin": lower("vmin"),
            "vmax": upper("vmax"),
            "vsum": old.vsum + new.vsum,
            "n": old.n + new.n,
        },
    )


def after_insert(s: Session, run_id: int, rows) -> None:
    """Fold the new (update, env_steps, key, value) rows into their buckets.

    Points are only ever appended (a resume first truncates, after_truncate), so a bucket's
    min / max / sum / count merge exactly with the new rows' own: the write costs what it
    adds, where rebuilding the touched 1,024-update buckets from the points read up to 20k
    points per flush (16 writer runs starved on SQLite: docs/BENCHMARKS.md "Ingestion").
    """
    if rows:
        s.execute(_upsert(s), [{"run_id": run_id, **m} for m in _merge(rows)])


def after_truncate(s: Session, run_id: int, update: int) -> None:
    """Points after ``update`` were deleted: drop their buckets, rebuild the ones cut in two."""
    for level in LEVELS:
        b = update // level
        s.execute(
            delete(MetricRollup).where(
                MetricRollup.run_id == run_id,
                MetricRollup.level == level,
                MetricRollup.bucket >= b,
            )
        )
        _rebuild(s, run_id, level, MetricPoint.update.between(b * level, update))
