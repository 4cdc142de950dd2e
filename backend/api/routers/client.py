"""Runs trained elsewhere: what the Python client (``import avnav``) and the importers send.

``POST /api/client/runs`` opens a run by its key (the same key finds the same run again: a
re-sync, a restarted script); ``POST /api/runs/{id}/log`` adds points and episodes, idempotent
by (key, step), and is the script's heartbeat: its answer says whether the dashboard asked the
run to stop; ``POST /api/runs/{id}/finish`` ends it. Points that cannot be stored (NaN, a key
past 100 characters) are skipped and named in the answer; the rest are kept.
"""

from __future__ import annotations

import re
from typing import Any, Literal

from fastapi import APIRouter, Depends, HTTPException
from pydantic import Field

from ... import floor_plans, ingest
from ...inputs import MAX_NAME, MAX_NOTES, MAX_TAGS, NO_NUL, Tag
from ...store import Store
from ..deps import RunId, get_store, not_found, require_token
from ..schemas import Out, RunDetail, Strict

router = APIRouter(tags=["client"])

KEY = r"^[A-Za-z0-9][A-Za-z0-9_.:-]{0,63}$"
MAX_POINTS = 100_000  # per request (the client sends a few thousand at a time)
MAX_EPISODES = 2_000


class ClientRunIn(Strict):
    key: str = Field(pattern=KEY, description="the client's id for the run (finds it again)")
    name: str = Field(min_length=1, max_length=MAX_NAME, pattern=NO_NUL)
    config: dict[str, Any] = Field(
        default_factory=dict, description="settings, as the script has them"
    )
    tags: list[Tag] = Field(default_factory=list, max_length=MAX_TAGS)
    notes: str = Field("", max_length=MAX_NOTES, pattern=NO_NUL)
    source: Literal["client", "tensorboard", "soundspaces"] = "client"
    owner: str = Field(min_length=1, max_length=200, pattern=NO_NUL,
                       description="the process logging it (host:pid:...)")  # fmt: skip


class ClientRunOut(Out):
    id: int
    created: bool = Field(description="false: the key's run already existed (a re-sync)")
    status: str
    cancel_requested: bool


class FloorPlanIn(Strict):
    # Checked with the plan (a bad one is a problem named in the answer, the rest is kept).
    scene_id: str = Field(min_length=1, max_length=200)
    plan: dict[str, Any] = Field(
        description="{grid: rows of 0/1, cell: metres, origin: [x, y]} or "
        "{image: base64 PNG, bounds: [x0, y0, x1, y1]}"
    )


class LogIn(Strict):
    owner: str = Field(min_length=1, max_length=200, pattern=NO_NUL)
    points: list[list[Any]] = Field(
        default_factory=list,
        max_length=MAX_POINTS,
        description="[key, step, value] or [key, step, value, wall_time]",
    )
    episodes: list[dict[str, Any]] = Field(default_factory=list, max_length=MAX_EPISODES)
    floor_plans: list[FloorPlanIn] = Field(default_factory=list, max_length=50)


class LogOut(Out):
    points_written: int
    points_present: int = Field(description="already stored (a retry): not written again")
    episodes_written: int
    episodes_present: int = Field(
        0, description="already stored (the same split, id and checkpoint): not written again"
    )
    problems: list[str] = Field(description="what was skipped, and why (naming the key)")
    status: str
    cancel_requested: bool = Field(description="the dashboard asked the run to stop")


class FinishIn(Strict):
    owner: str = Field(min_length=1, max_length=200, pattern=NO_NUL)
    status: Literal["finished", "failed", "cancelled"]
    error: str | None = Field(None, max_length=MAX_NOTES, pattern=NO_NUL)


def _ingest_errors(run_id: int | None = None):
    """IngestError -> 409 naming what conflicts (a key of another source's run, a run a worker
    trains here, a config past its size: what the schema cannot state); a missing run -> 404."""
    import contextlib

    @contextlib.contextmanager
    def guard():
        try:
            yield
        except KeyError:
            raise not_found("run", run_id) from None
        except ingest.IngestError as exc:
            raise HTTPException(409, str(exc)) from None

    return guard()


@router.post("/api/client/runs", response_model=ClientRunOut, dependencies=[Depends(require_token)])
def open_client_run(body: ClientRunIn, store: Store = Depends(get_store)):
    """Open the run of ``key`` (created if new, running under ``owner``)."""
    spec = ingest.ExternalRun(body.source, body.key, body.name, body.config, list(body.tags),
                              body.notes, body.owner)  # fmt: skip
    with _ingest_errors(), store.write() as s:
        run, created = ingest.open_run(s, spec)
        return ClientRunOut(id=run.id, created=created, status=run.status,
                            cancel_requested=run.cancel_requested)  # fmt: skip


@router.post("/api/runs/{run_id}/log", response_model=LogOut, dependencies=[Depends(require_token)])
def log_to_run(run_id: RunId, body: LogIn, store: Store = Depends(get_store)):
    """Points, episodes and floor plans of a run trained elsewhere; also its heartbeat."""
    good, problems = ingest.check_points(body.points)
    with _ingest_errors(run_id), store.write() as s:
        run = ingest.locked_run(s, run_id)
        written = ingest.add_points(s, run_id, good)
        rows = []
        for e in body.episodes:
            row, why = ingest.check_episode(e, run)
            problems += why
            if row is not None:
                rows.append(row)
        episodes = ingest.add_episodes(s, run, rows)
        for fp in body.floor_plans:
            if not re.fullmatch(r"[\w.-]{1,128}", fp.scene_id):
                problems.append(f"scene {ingest.shown(fp.scene_id)}: a floor plan's scene is 1 "
                                "to 128 letters, digits, '_', '.' or '-'")  # fmt: skip
                continue
            try:
                ingest.add_floor_plan(
                    s, run_id, fp.scene_id, floor_plans.from_client(fp.scene_id, fp.plan)
                )
            except ingest.IngestError as exc:
                problems += [f"scene {fp.scene_id}: {p}" for p in exc.problems]
        ingest.heartbeat(s, run, body.owner)
        return LogOut(
            points_written=written,
            points_present=len(good) - written,
            episodes_written=episodes,
            episodes_present=len(rows) - episodes,
            problems=problems[:100],
            status=run.status,
            cancel_requested=run.cancel_requested,
        )


@router.post(
    "/api/runs/{run_id}/finish", response_model=RunDetail, dependencies=[Depends(require_token)]
)
def finish_run(run_id: RunId, body: FinishIn, store: Store = Depends(get_store)):
    """End a run trained elsewhere: finished, failed (with its reason) or cancelled."""
    with _ingest_errors(run_id), store.write() as s:
        run = ingest.locked_run(s, run_id)
        ingest.finish(s, run, body.status, body.error)
    return RunDetail.of(store.get_run(run_id))
