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
from sqlalchemy import delete, func, insert, literal, select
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


_COLUMNS = ("key", "level", "bucket", "upd_lo", "upd_hi", "env_lo", "env_hi", "vmin", "vmax",
            "vsum", "n")  # fmt: skip


def _merge(rows) -> list[tuple]:
    """Rollup rows (_COLUMNS) of the new (update, env_steps, key, value) rows alone, every
    level (grouped in numpy: a flush carries up to ~100k points)."""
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
        columns = [
            [names[i] for i in c[starts].tolist()],
            [level] * len(starts),
            b[starts].tolist(),
            np.minimum.reduceat(u, starts).tolist(),  # Python ints / floats
            np.maximum.reduceat(u, starts).tolist(),
            np.minimum.reduceat(e, starts).tolist(),
            np.maximum.reduceat(e, starts).tolist(),
            np.minimum.reduceat(v, starts).tolist(),
            np.maximum.reduceat(v, starts).tolist(),
            np.add.reduceat(v, starts).tolist(),
            np.diff(np.r_[starts, len(c)]).tolist(),
        ]
        out.extend(zip(*columns, strict=True))
    return out


def _upsert_sql(mark: str) -> str:
    """INSERT .. ON CONFLICT DO UPDATE merging into the stored bucket, in the SQL SQLite and
    Postgres share (CASE keeps min/max portable: LEAST is not SQLite); ``mark`` is the
    driver's parameter placeholder."""
    table = "metric_rollups"

    def lower(c):
        return f"{c} = CASE WHEN excluded.{c} < {table}.{c} THEN excluded.{c} ELSE {table}.{c} END"

    def upper(c):
        return f"{c} = CASE WHEN excluded.{c} > {table}.{c} THEN excluded.{c} ELSE {table}.{c} END"

    names = ", ".join(f'"{c}"' for c in ("run_id", *_COLUMNS))
    marks = ", ".join([mark] * (1 + len(_COLUMNS)))
    merged = [lower("upd_lo"), upper("upd_hi"), lower("env_lo"), upper("env_hi"),
              lower("vmin"), upper("vmax"), f"vsum = {table}.vsum + excluded.vsum",
              f"n = {table}.n + excluded.n"]  # fmt: skip
    return (f"INSERT INTO {table} ({names}) VALUES ({marks}) ON CONFLICT "
            f'(run_id, "key", level, bucket) DO UPDATE SET {", ".join(merged)}')  # fmt: skip


_SQL = {"sqlite": _upsert_sql("?"), "postgresql": _upsert_sql("%s")}


def after_insert(s: Session, run_id: int, rows) -> None:
    """Fold the new (update, env_steps, key, value) rows into their buckets.

    Points are only ever appended (a resume first truncates, after_truncate), so a bucket's
    min / max / sum / count merge exactly with the new rows' own: the write costs what it
    adds, where rebuilding the touched 1,024-update buckets from the points read up to 20k
    points per flush (16 writer runs starved on SQLite: docs/BENCHMARKS.md "Ingestion").
    Straight through the driver, as the points are (store._copy_rows): SQLAlchemy building
    each bucket's parameters cost more than the upsert (58 % of importing a million points
    logged every 7,500 frames, where every point is a bucket of its own).
    """
    if not rows:
        return
    sql = _SQL[s.get_bind().dialect.name]
    dbapi = s.connection().connection.driver_connection
    values = [(run_id, *m) for m in _merge(rows)]
    if s.get_bind().dialect.name == "postgresql":
        with dbapi.cursor() as cur:
            cur.executemany(sql, values)
    else:
        dbapi.executemany(sql, values)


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
