"""Read-side queries for the API: run lists, downsampled series, episodes, stream cursors.

Writers live in store.py; everything here is one short read transaction.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sqlalchemy import String, cast, func, or_, select

from .models import Checkpoint, Episode, MetricPoint, Run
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


def _like(text: str) -> str:
    escaped = text.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
    return f"%{escaped}%"


def list_runs(
    store: Store, where: RunFilter, sort: str = "-id", limit: int = 50, offset: int = 0
) -> tuple[int, list[Run]]:
    """(total matching, one page of runs)."""
    desc = sort.startswith("-")
    field = sort.removeprefix("-")
    if field not in SORTABLE:
        raise ValueError(f"sort: {field!r} is not one of {', '.join(SORTABLE)}")
    conditions = []
    for column, value in (
        (Run.status, where.status),
        (Run.preset, where.preset),
        (Run.fusion, where.fusion),
        (Run.sweep_id, where.sweep_id),
    ):
        if value is not None:
            conditions.append(column == value)
    if where.tag:
        # Tags are a JSON list; its text holds each tag quoted, on SQLite and Postgres alike.
        conditions.append(cast(Run.tags, String).like(_like(f'"{where.tag}"'), escape="\\"))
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
    with store.read() as s:
        total = s.scalar(select(func.count()).select_from(Run).where(*conditions))
        page = s.scalars(
            select(Run).where(*conditions).order_by(order, Run.id).limit(limit).offset(offset)
        )
        return int(total or 0), list(page)


def metric_keys(store: Store, run_id: int) -> list[str]:
    with store.read() as s:
        rows = s.scalars(select(MetricPoint.key).where(MetricPoint.run_id == run_id).distinct())
        return sorted(rows)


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

    Short series come back whole. Long ones are cut into ``max_points // 2`` buckets along the
    axis; each bucket gives its mean (``y``) and its min and max (``y_min``, ``y_max``), so a
    chart that draws the band keeps every spike of the full series.
    """
    x = MetricPoint.update if axis == "update" else MetricPoint.env_steps
    where = [MetricPoint.run_id == run_id, MetricPoint.key == key]
    if start is not None:
        where.append(x >= start)
    if end is not None:
        where.append(x <= end)
    out: dict[str, Any] = {"key": key, "axis": axis, "downsampled": False}
    with store.read() as s:
        count, lo, hi = s.execute(
            select(func.count(), func.min(x), func.max(x)).where(*where)
        ).one()
        out["count"] = int(count)
        if not count:
            return out | {"x": [], "y": [], "y_min": [], "y_max": []}
        if count <= max_points:
            rows = s.execute(select(x, MetricPoint.value).where(*where).order_by(x)).all()
            xs = [r[0] for r in rows]
            ys = [r[1] for r in rows]
            return out | {"x": xs, "y": ys, "y_min": ys, "y_max": ys}
        buckets = max(1, max_points // 2)
        b = (x - lo) * buckets // (hi - lo + 1)  # integer bucket index 0 .. buckets - 1
        rows = s.execute(
            select(
                func.min(x),
                func.max(x),
                func.avg(MetricPoint.value),
                func.min(MetricPoint.value),
                func.max(MetricPoint.value),
            )  # fmt: skip
            .where(*where)
            .group_by(b)
            .order_by(func.min(x))
        ).all()
    return out | {
        "downsampled": True,
        "x": [(r[0] + r[1]) / 2 for r in rows],
        "y": [float(r[2]) for r in rows],
        "y_min": [r[3] for r in rows],
        "y_max": [r[4] for r in rows],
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
    conditions = []
    for column, value in (
        (Episode.kind, where.kind),
        (Episode.split, where.split),
        (Episode.sounds, where.sounds),
        (Episode.checkpoint_update, where.checkpoint),
        (Episode.episode_id, where.episode_id),
    ):
        if value is not None:
            conditions.append(column == value)
    if where.blank == "none":
        conditions.append(Episode.blank.is_(None))
    elif where.blank is not None:
        conditions.append(Episode.blank == where.blank)
    return conditions


def episodes(
    store: Store, run_id: int, where: EpisodeFilter, limit: int = 100, offset: int = 0
) -> tuple[int, list[Episode]]:
    conditions = [Episode.run_id == run_id, *_episode_conditions(where)]
    with store.read() as s:
        total = s.scalar(select(func.count()).select_from(Episode).where(*conditions))
        page = s.scalars(
            select(Episode).where(*conditions).order_by(Episode.id).limit(limit).offset(offset)
        )
        return int(total or 0), list(page)


def same_episode(
    store: Store, run_ids: list[int], episode_id: str, split: str, sounds: str
) -> dict[int, Episode | None]:
    """The episode ``episode_id`` as each run last evaluated it (unprobed, latest checkpoint)."""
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
                .order_by(Episode.checkpoint_update.desc(), Episode.id.desc())
                .limit(1)
            ).first()
    return out


# ---- live streams -------------------------------------------------------------------------


def points_after(store: Store, run_id: int, after: int, limit: int = 5000) -> list[tuple]:
    """(id, key, update, env_steps, value) of the points newer than id ``after``."""
    with store.read() as s:
        rows = s.execute(
            select(
                MetricPoint.id,
                MetricPoint.key,
                MetricPoint.update,
                MetricPoint.env_steps,
                MetricPoint.value,
            )
            .where(MetricPoint.run_id == run_id, MetricPoint.id > after)
            .order_by(MetricPoint.id)
            .limit(limit)
        )
        return [tuple(r) for r in rows]


def episodes_after(store: Store, run_id: int, after: int, limit: int = 200) -> list[Episode]:
    with store.read() as s:
        q = (
            select(Episode)
            .where(Episode.run_id == run_id, Episode.id > after)
            .order_by(Episode.id)
            .limit(limit)
        )
        return list(s.scalars(q))


def run_states(store: Store) -> dict[int, tuple]:
    """What the run list shows live, per run: status, progress, update, fps, best val SPL."""
    with store.read() as s:
        rows = s.execute(
            select(
                Run.id,
                Run.status,
                Run.progress,
                Run.update,
                Run.env_steps,
                Run.fps,
                Run.best_val_spl,
                Run.best_val_sr,
                Run.best_val_sna,
            )  # fmt: skip
        )
        return {r[0]: tuple(r[1:]) for r in rows}


STATE_FIELDS = (
    "status", "progress", "update", "env_steps", "fps", "best_val_spl", "best_val_sr",
    "best_val_sna",
)  # fmt: skip
