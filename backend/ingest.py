"""Runs trained elsewhere, into the store: a client's script (``import avnav``), TensorBoard logs,
SoundSpaces run folders.

Such a run has no ``RunConfig``: its config is what its script or folder says, kept as given,
with the fields that lists filter on (seed, fusion, dataset, sounds) copied when present. Its
points are idempotent by (run, key, step): a retry, a re-sync of a spool or a re-import writes
only what is not there yet (the first value of a point stays). Its episodes are idempotent by
(split, episode id, checkpoint, draw, probe). Everything here works inside the caller's write
transaction (``Store.write()``), so an import is all or nothing.

Every value is checked first: a name, key, value or episode that the store cannot hold is an
``IngestError`` that names it, never a database error half-way.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from datetime import timedelta
from typing import Any

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from trainer.tracking import EPISODE_FIELDS, SOURCES

from . import notices, rollups
from .inputs import MAX_DATASET, MAX_NAME, MAX_NOTES, MAX_TAGS
from .models import Episode, FloorPlan, MetricPoint, Run, utcnow
from .store import _EPISODE_COLUMNS, _EPISODE_DEFAULTS, _EPISODE_JSON, _copy_rows

MAX_KEY = 100  # the metric_points key column
MAX_EXTERNAL_ID = 64  # the runs table's external_id column
# Steps and updates are 32-bit integer columns on Postgres.
MAX_STEP = 2**31 - 1
MAX_CONFIG_BYTES = 256 * 1024  # a config is a page of settings, not a data file
MAX_TRAJECTORY = 10_000  # poses of one episode (SoundSpaces ends an episode at 500 steps)
CHUNK = 100_000  # points written per statement: an import's memory stays bounded
SPLITS = ("train", "val", "test")
# The episode fields a client may send beside its metrics; the rest come from the run.
EPISODE_TEXT = {"episode_id": 64, "scene_id": 200, "sound": 200, "blank": 16, "blank_mode": 16}
EPISODE_METRICS = ("success", "spl", "sna", "softspl", "geodesic_distance", "distance_to_goal")
EPISODE_COUNTS = ("num_steps", "num_action", "collisions", "checkpoint_update", "draw")
# Run states a script or an import may end in.
ENDINGS = ("finished", "failed", "cancelled")


class IngestError(ValueError):
    """What was sent cannot be stored: ``problems`` says what, naming the key or field."""

    def __init__(self, problems: Sequence[str]):
        self.problems = list(problems)
        more = f" (and {len(self.problems) - 5} more)" if len(self.problems) > 5 else ""
        super().__init__("; ".join(self.problems[:5]) + more)


def shown(text: Any, most: int = 60) -> str:
    """A name as an error message quotes it: cut, so a 10 MB key gives a one-line message."""
    text = str(text)
    return repr(text if len(text) <= most else text[:most] + "...") + (
        f" ({len(text):,} characters)" if len(text) > most else ""
    )


@dataclass
class ExternalRun:
    """A run trained elsewhere, as its client or importer describes it."""

    source: str
    external_id: str  # finds the run again: a client's run key, an imported folder's
    name: str
    config: dict[str, Any] = field(default_factory=dict)
    tags: list[str] = field(default_factory=list)
    notes: str = ""
    # The client process writing it while it runs (its heartbeat keeps the run alive); None
    # for an import, which is finished once written.
    owner: str | None = None

    def check(self) -> None:
        problems = []
        if self.source not in SOURCES or self.source == "worker":
            problems.append(
                f"source: {self.source!r} is not one of client, tensorboard, soundspaces"
            )
        if not (0 < len(self.external_id) <= MAX_EXTERNAL_ID) or "\x00" in self.external_id:
            problems.append(f"key: {shown(self.external_id)} must be 1 to 64 characters")
        if not (0 < len(self.name) <= MAX_NAME) or "\x00" in self.name:
            problems.append(f"name: {shown(self.name)} must be 1 to {MAX_NAME} characters")
        if len(self.notes) > MAX_NOTES or "\x00" in self.notes:
            problems.append(f"notes: at most {MAX_NOTES:,} characters, no NUL")
        if not isinstance(self.config, dict):
            problems.append("config: must be an object of settings")
        else:
            try:
                text = json.dumps(self.config, allow_nan=False)
            except (TypeError, ValueError) as exc:
                problems.append(f"config: not JSON without NaN ({exc})")
            else:
                if len(text) > MAX_CONFIG_BYTES:
                    problems.append(f"config: {len(text):,} bytes, at most {MAX_CONFIG_BYTES:,}")
                if "\\u0000" in text:
                    problems.append("config: a text holds a NUL character")
        if len(self.tags) > MAX_TAGS or any(
            not isinstance(t, str) or not (0 < len(t) <= 64) or t != t.strip() for t in self.tags
        ):
            problems.append(f"tags: at most {MAX_TAGS} tags of 1 to 64 characters, no blanks")
        if problems:
            raise IngestError(problems)


def _copied(config: dict) -> dict[str, Any]:
    """The config fields run lists filter on, when the config has them in a usable form."""
    seed = config.get("seed")
    sounds = config.get("sounds")
    return {
        "seed": seed if isinstance(seed, int) and not isinstance(seed, bool) and
        abs(seed) < 2**31 else 0,
        "fusion": str(config.get("fusion", ""))[:32],
        "dataset": str(config.get("dataset", ""))[:MAX_DATASET],
        "sounds": sounds if sounds in ("heard", "unheard") else "",
    }  # fmt: skip


def open_run(s: Session, spec: ExternalRun, status: str = "running") -> tuple[Run, bool]:
    """The run with ``spec.external_id`` (created when there is none): (run, created). A client
    that opens its run again (a re-sync, a script restarted with the same key) takes it over:
    it is running again under the new owner."""
    spec.check()
    run = s.scalars(
        select(Run).where(Run.external_id == spec.external_id).with_for_update()
    ).one_or_none()
    now = utcnow()
    if run is not None:
        if run.source != spec.source:
            raise IngestError(
                [f"key: {shown(spec.external_id)} is run {run.id}'s, which came from {run.source}"]
            )
        if spec.owner is not None and status == "running" and run.status != "running":
            run.status, run.error, run.finished_at = "running", None, None
        if spec.owner is not None:
            run.worker_id, run.heartbeat_at = spec.owner, now
        return run, False
    run = Run(
        name=spec.name,
        status=status,
        source=spec.source,
        external_id=spec.external_id,
        config=spec.config,
        **_copied(spec.config),
        tags=list(dict.fromkeys(spec.tags)),
        notes=spec.notes,
        created_at=now,
        started_at=now,
        finished_at=None if status == "running" else now,
        heartbeat_at=now,
        worker_id=spec.owner if status == "running" else None,
        cancel_requested=False,
        attempts=1,
        progress=0.0,
        update=0,
        env_steps=0,
    )
    s.add(run)
    s.flush()
    return run, True


def locked_run(s: Session, run_id: int) -> Run:
    """A run trained elsewhere, locked for this transaction (KeyError: no such run;
    IngestError: one our worker trains, which only it writes)."""
    run = s.scalars(select(Run).where(Run.id == run_id).with_for_update()).one_or_none()
    if run is None:
        raise KeyError(run_id)
    if run.source == "worker":
        raise IngestError([f"run {run_id} is trained by a worker here: only its worker logs to it"])
    return run


def check_points(rows: Iterable[Sequence]) -> tuple[list[tuple[str, int, float, float]], list[str]]:
    """(key, step, value[, wall_time]) rows as the store keeps them, and what was wrong with the
    others (each problem once per key, naming it)."""
    good, problems, seen = [], [], set()

    def bad(key, text):
        name = shown(key)
        if (name, text) not in seen:
            seen.add((name, text))
            problems.append(f"{name}: {text}")

    now = time.time()
    for row in rows:
        # The common point, as the client sends it, checked in one go (a third of the time).
        if type(row) is list and len(row) == 4:
            key, step, value, wall = row
            if (type(key) is str and type(step) is int and type(value) is float
                    and type(wall) is float and 0 < len(key) <= MAX_KEY
                    and 0 <= step <= MAX_STEP and value - value == 0.0 and wall - wall == 0.0
                    and "\x00" not in key):  # fmt: skip
                good.append((key, step, value, wall))
                continue
        if not isinstance(row, list | tuple) or len(row) not in (3, 4):
            bad(row, "a point is [key, step, value] or [key, step, value, wall_time]")
            continue
        key, step, value = row[0], row[1], row[2]
        wall = row[3] if len(row) == 4 else now
        if not isinstance(key, str) or not (0 < len(key) <= MAX_KEY) or "\x00" in key:
            bad(key, f"a metric key is a text of 1 to {MAX_KEY} characters")
        elif isinstance(step, bool) or not isinstance(step, int) or not 0 <= step <= MAX_STEP:
            bad(key, f"step {shown(step, 20)} is not a whole number from 0 to {MAX_STEP:,}")
        elif isinstance(value, bool) or not isinstance(value, int | float):
            bad(key, f"value {shown(value, 20)} at step {step} is not a number")
        elif not _finite(value):
            bad(key, f"value {shown(value, 20)} at step {step} is not finite (skipped)")
        elif isinstance(wall, bool) or not isinstance(wall, int | float) or not _finite(wall):
            bad(key, f"wall_time {shown(wall, 20)} at step {step} is not a number")
        else:
            good.append((key, step, float(value), float(wall)))
    return good, problems


def add_points(s: Session, run_id: int, rows: Sequence[tuple[str, int, float, float]]) -> int:
    """Write the checked ``rows`` (check_points) that the run does not have yet (by key and
    step; within ``rows`` the first of a key and step counts); the number written."""
    if not rows:
        return 0
    lo = min(r[1] for r in rows)
    hi = max(r[1] for r in rows)
    # By key, then step: the series index answers it without reading the run's other points.
    have = {
        tuple(r)
        for r in s.execute(
            select(MetricPoint.key, MetricPoint.update).where(
                MetricPoint.run_id == run_id,
                MetricPoint.key.in_({r[0] for r in rows}),
                MetricPoint.update.between(lo, hi),
            )
        )
    }
    fresh = []
    for key, step, value, wall in rows:
        if (key, step) not in have:
            have.add((key, step))
            fresh.append((key, step, value, wall))
    for i in range(0, len(fresh), CHUNK):
        part = fresh[i : i + CHUNK]
        # A run trained elsewhere counts in its own steps (frames, for SoundSpaces): both axes.
        _copy_rows(
            s,
            "metric_points",
            ("run_id", "key", "update", "env_steps", "value", "wall_time"),
            ((run_id, k, st, st, v, w) for k, st, v, w in part),
        )
        rollups.after_insert(s, run_id, [(st, st, k, v) for k, st, v, _ in part])
    if fresh:
        last = max(r[1] for r in fresh)
        s.execute(
            update(Run)
            .where(Run.id == run_id, Run.update < last)
            .values(update=last, env_steps=last)
        )
    return len(fresh)


def _finite(value: int | float) -> bool:
    """A finite float64 (an int past it, 10**400, is not: math.isfinite would raise)."""
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


def _number(value, name: str, problems: list[str], where: str, whole: bool = False):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int if whole else int | float):
        problems.append(
            f"{where}: {name} {shown(value, 20)} is not a {'whole ' if whole else ''}number"
        )
        return None
    if not _finite(value):
        problems.append(f"{where}: {name} {shown(value, 20)} is not finite")
        return None
    if whole and not 0 <= value <= MAX_STEP:  # the integer columns' range, on every database
        problems.append(f"{where}: {name} {shown(value, 20)} is not from 0 to {MAX_STEP:,}")
        return None
    return value if whole else float(value)


def _poses(value, width: int, name: str, problems: list[str], where: str) -> list[list[float]]:
    """A list of [x, y] or [x, y, heading] with finite numbers (empty when not given)."""
    if value is None:
        return []
    if not isinstance(value, list | tuple) or len(value) > MAX_TRAJECTORY:
        problems.append(f"{where}: {name} must be a list of at most {MAX_TRAJECTORY:,} points")
        return []
    out = []
    for p in value:
        ok = isinstance(p, list | tuple) and len(p) in (2, width) and all(
            isinstance(v, int | float) and not isinstance(v, bool) and _finite(v) for v in p
        )  # fmt: skip
        if not ok:
            problems.append(f"{where}: {name} has a point that is not {width} finite numbers")
            return []
        out.append([float(v) for v in p] + [0.0] * (width - len(p)))
    return out


def check_episode(e: dict, run: Run) -> tuple[dict | None, list[str]]:
    """One episode as a row of the episodes table (None, and why, when it cannot be one).
    ``success`` and ``spl`` are required (every table and comparison needs them); the split,
    the sounds and the kind default to the run's."""
    problems: list[str] = []
    eid = e.get("episode_id")
    where = f"episode {shown(eid, 40)}"
    if not isinstance(e, dict):
        return None, ["an episode is an object of fields"]
    unknown = sorted(set(e) - set(EPISODE_FIELDS) - {"goal", "kind", "update"})
    if unknown:
        problems.append(f"{where}: unknown fields {', '.join(map(shown, unknown[:5]))}")
    row: dict[str, Any] = {}
    for name, most in EPISODE_TEXT.items():
        value = e.get(name, "" if name in ("scene_id", "sound") else None)
        if value is None and name != "episode_id":
            row[name] = None
        elif not isinstance(value, str) or not (len(value) <= most) or "\x00" in value or (
            name == "episode_id" and not value
        ):  # fmt: skip
            problems.append(f"{where}: {name} must be a text of at most {most} characters")
        else:
            row[name] = value
    split = e.get("split", "test")
    if split not in SPLITS:
        problems.append(f"{where}: split {shown(split, 20)} is not one of {', '.join(SPLITS)}")
    sounds = e.get("sounds", run.sounds or "heard")
    if sounds not in ("heard", "unheard"):
        problems.append(f"{where}: sounds {shown(sounds, 20)} is not heard or unheard")
    kind = e.get("kind", "eval")
    if kind not in ("eval", "train"):
        problems.append(f"{where}: kind {shown(kind, 20)} is not eval or train")
    for name in EPISODE_METRICS:
        row[name] = _number(e.get(name), name, problems, where)
    for name in EPISODE_COUNTS:
        row[name] = _number(e.get(name), name, problems, where, whole=True)
    for name in ("success", "spl"):
        if name not in e:
            problems.append(f"{where}: {name} is missing (every table needs it)")
    for name in ("success", "spl", "sna", "softspl"):
        if row.get(name) is not None and not 0.0 <= row[name] <= 1.0:
            problems.append(f"{where}: {name} {row[name]} is not within [0, 1]")
    row["trajectory"] = _poses(e.get("trajectory"), 3, "trajectory", problems, where)
    path = e.get("shortest_path")
    if path is None and e.get("goal") is not None:
        path = [e["goal"]]  # a goal alone: drawn as the path's end
    row["shortest_path"] = _poses(path, 2, "shortest_path", problems, where)
    step = e.get("update", run.update)
    if isinstance(step, bool) or not isinstance(step, int) or not 0 <= step <= MAX_STEP:
        problems.append(f"{where}: update {shown(step, 20)} is not a whole number from 0")
    if problems:
        return None, problems
    row.update(split=split, sounds=sounds, kind=kind, update=step, env_steps=step)
    row["draw"] = row["draw"] or 0
    return row, []


def _episode_key(row: dict) -> tuple:
    return (row["kind"], row["split"], row["episode_id"], row["checkpoint_update"], row["draw"],
            row["blank"], row["blank_mode"])  # fmt: skip


def add_episodes(s: Session, run: Run, rows: Sequence[dict]) -> int:
    """Write checked episode rows (check_episode) the run does not have yet; the number written."""
    if not rows:
        return 0
    have = {
        tuple(r)
        for r in s.execute(
            select(
                Episode.kind,
                Episode.split,
                Episode.episode_id,
                Episode.checkpoint_update,
                Episode.draw,
                Episode.blank,
                Episode.blank_mode,
            ).where(  # fmt: skip
                Episode.run_id == run.id, Episode.episode_id.in_({r["episode_id"] for r in rows})
            )
        )
    }
    fresh = []
    for row in rows:
        key = _episode_key(row)
        if key not in have:
            have.add(key)
            fresh.append(row)
    values = []
    for r in fresh:
        full = {**_EPISODE_DEFAULTS, **r, "run_id": run.id}
        values.append(
            tuple(json.dumps(full[c]) if c in _EPISODE_JSON else full[c] for c in _EPISODE_COLUMNS)
        )
    for i in range(0, len(values), CHUNK):
        _copy_rows(s, "episodes", _EPISODE_COLUMNS, values[i : i + CHUNK])
    return len(fresh)


def add_floor_plan(s: Session, run_id: int, scene_id: str, plan: dict) -> None:
    """Keep (or replace) the floor plan of one of the run's scenes (floor_plans.plan_of)."""
    s.merge(FloorPlan(run_id=run_id, scene_id=scene_id, plan=plan))


def heartbeat(s: Session, run: Run, owner: str) -> None:
    """The client is alive. A run marked crashed while its script was out of reach (the server
    was down longer than the heartbeat timeout) runs again: it was only unheard from."""
    if run.status == "failed" and (run.error or "").startswith(CRASHED):
        run.status, run.error, run.finished_at = "running", None, None
    if run.status == "running":
        run.worker_id, run.heartbeat_at = owner, utcnow()


def finish(s: Session, run: Run, status: str, error: str | None = None) -> None:
    """End a run trained elsewhere (its script finished, failed or stopped on a cancel)."""
    if status not in ENDINGS:
        raise IngestError([f"status: {status!r} is not one of {', '.join(ENDINGS)}"])
    run.status, run.error, run.worker_id = status, (error or None) and error[:MAX_NOTES], None
    run.finished_at, run.phase, run.eta_seconds = utcnow(), None, None
    if status == "finished":
        run.progress = 1.0
    if status in notices.EVENTS:
        notices.record_run(s, run, status, run.finished_at)


CRASHED = "crashed:"


def fail_stale(s: Session, timeout_s: float) -> list[int]:
    """Mark failed the client runs whose script has not been heard from for ``timeout_s``
    (it died without ``finish()``); their ids."""
    cutoff = utcnow() - timedelta(seconds=timeout_s)
    failed = list(
        s.scalars(
            update(Run)
            .where(Run.status == "running", Run.source == "client", Run.heartbeat_at < cutoff)
            .values(
                status="failed",
                worker_id=None,
                finished_at=utcnow(),
                phase=None,
                eta_seconds=None,
                error=f"{CRASHED} its script sent nothing for {timeout_s:g} s (it ended without "
                "finish(), or lost its connection)",
            )
            .returning(Run.id)
        )
    )
    for run_id in failed:
        run = s.get(Run, run_id, populate_existing=True)
        notices.record_run(s, run, "failed", run.finished_at)
    return failed
