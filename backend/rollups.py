"""Summaries of every metric series per 64 and per 1,024 updates, kept next to the points.

A 1,000,000-point series is 977 rows of 1,024 updates: downsampling it to a chart's 2,000
points reads those instead of the points (~11 ms, where a GROUP BY over the points grows
with them: 230 ms for 100k, docs/BENCHMARKS.md); the 64-update level serves shorter series
and zoomed-in ranges. Rollups are rebuilt
from the points for exactly the buckets a write touches, inside the same transaction, so they
can never disagree with the points.
"""

from __future__ import annotations

from sqlalchemy import and_, delete, func, insert, literal, or_, select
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


def after_insert(s: Session, run_id: int, rows) -> None:
    """Rebuild the buckets the new (update, env_steps, key, value) rows fall in."""
    spans: dict[str, tuple[int, int]] = {}
    for u, _, k, _ in rows:
        lo, hi = spans.get(k, (u, u))
        spans[k] = (min(lo, u), max(hi, u))
    for level in LEVELS:
        touched = []
        for key, (lo, hi) in spans.items():
            b0, b1 = lo // level, hi // level
            s.execute(
                delete(MetricRollup).where(
                    MetricRollup.run_id == run_id,
                    MetricRollup.key == key,
                    MetricRollup.level == level,
                    MetricRollup.bucket.between(b0, b1),
                )
            )
            touched.append(
                and_(
                    MetricPoint.key == key,
                    MetricPoint.update.between(b0 * level, (b1 + 1) * level - 1),
                )
            )
        _rebuild(s, run_id, level, or_(*touched))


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
