"""Live streams (server-sent events) of one run and of the run list.

A run's stream sends ``points`` (new metric points, in batches), ``episode`` (each new
episode), ``status`` (status changes, the whole run), ``progress`` (update, frames, fps after
each update) and ``end`` once the run has stopped and
everything it logged has been sent. Every event's id is the cursor ``<point id>.<episode
id>.<status>``: a client that reconnects with ``Last-Event-ID`` gets exactly what came after it,
nothing twice. Points whose update a resumed run logs again arrive again, with newer ids: the
client keeps the latest value per (key, update).
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterable
from typing import Literal

from fastapi import APIRouter, Depends, Header, HTTPException, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.sse import EventSourceResponse, ServerSentEvent

from ... import queries
from ...store import Store
from ..deps import RunId, get_store
from ..schemas import EpisodeOut, RunOut
from .runs import get_run

router = APIRouter(tags=["events"])
POLL_SECONDS = 0.25


MAX_ID = 2**62


async def _over(request: Request) -> bool:
    """The client left, or the server is stopping (its streams end so that it can stop at
    once; a client reconnects with its cursor and misses nothing)."""
    return request.app.state.closing.is_set() or await request.is_disconnected()


def parse_cursor(value: str | None) -> tuple[int, int, str]:
    if not value:
        return 0, 0, ""
    try:
        points, episodes, status = value.split(".", 2)
        points, episodes = int(points), int(episodes)
        if not (0 <= points <= MAX_ID and 0 <= episodes <= MAX_ID):
            raise ValueError("out of range")  # the database stores 64-bit ids
        return points, episodes, status
    except ValueError:
        raise HTTPException(
            422,
            f"Last-Event-ID {value!r}: expected <point id>.<episode id>.<status>, ids 0..2^62",
        ) from None


def stream_start(
    run_id: RunId,
    store: Store = Depends(get_store),
    last_event_id: str | None = Header(None, max_length=200),
    after: str | None = Query(
        None, max_length=200, description="start after this cursor (Last-Event-ID wins)"
    ),
) -> tuple[int, int, str]:
    """Checked before the stream starts, so a bad id or cursor is a plain 404 / 422."""
    get_run(store, run_id)
    return parse_cursor(last_event_id or after)


@router.get("/api/runs/{run_id}/events", response_class=EventSourceResponse)
async def run_events(
    run_id: RunId,
    request: Request,
    store: Store = Depends(get_store),
    start: tuple[int, int, str] = Depends(stream_start),
    keys: str | None = Query(None, max_length=2000, description="only these metric keys"),
    episodes: Literal["all", "eval", "train", "none"] = Query(
        "all", description="which episodes to send"
    ),
) -> AsyncIterable[ServerSentEvent]:
    """``after`` (or ``Last-Event-ID``) skips what a client already has, e.g. the cursor
    ``<last_point_id>.<last episode id>.`` of a /metrics and /episodes fetch."""
    points_seen, episodes_seen, status_seen = start
    key_list = [k.strip() for k in keys.split(",") if k.strip()] if keys else None
    kind = None if episodes in ("all", "none") else episodes
    update_seen = -1

    def cursor() -> str:
        return f"{points_seen}.{episodes_seen}.{status_seen}"

    while not await _over(request):
        run = await run_in_threadpool(store.get_run, run_id)
        if run is None:  # deleted while we watched
            yield ServerSentEvent(event="end", data={"status": "gone"}, id=cursor())
            return
        # Read the status before the rows: a run seen as stopped has logged everything below.
        stopped = run.status in queries.TERMINAL
        if run.status != status_seen:
            status_seen = run.status
            update_seen = run.update
            yield ServerSentEvent(
                event="status", data=RunOut.of(run).model_dump(mode="json"), id=cursor()
            )
        elif run.update != update_seen:
            update_seen = run.update
            progress = {k: getattr(run, k) for k in ("update", "env_steps", "progress", "fps")}
            yield ServerSentEvent(event="progress", data=progress, id=cursor())
        points = await run_in_threadpool(queries.points_after, store, run_id, points_seen, key_list)
        if points:
            points_seen = points[-1][0]
            data = [{"key": k, "update": u, "env_steps": e, "value": v} for _, k, u, e, v in points]
            yield ServerSentEvent(event="points", data=data, id=cursor())
        new_episodes = []
        if episodes != "none":
            new_episodes = await run_in_threadpool(
                queries.episodes_after, store, run_id, episodes_seen, kind
            )
        for episode in new_episodes:
            episodes_seen = episode.id
            data = EpisodeOut.model_validate(episode).model_dump(mode="json")
            yield ServerSentEvent(event="episode", data=data, id=cursor())
        if stopped and not points and not new_episodes:
            yield ServerSentEvent(event="end", data={"status": run.status}, id=cursor())
            return
        if not points and not new_episodes:
            await asyncio.sleep(POLL_SECONDS)


@router.get("/api/events", response_class=EventSourceResponse)
async def run_list_events(
    request: Request, store: Store = Depends(get_store)
) -> AsyncIterable[ServerSentEvent]:
    """``runs``: every run's live state once, then ``run`` for each run whose state changes
    (status, progress, update, fps, best val metrics) and ``removed`` for deleted ones."""
    seen: dict[int, tuple] = {}
    first = True
    while not await _over(request):
        states = await run_in_threadpool(queries.run_states, store)
        changed = [queries.state_row(i, s) for i, s in states.items() if seen.get(i) != s]
        if first:
            yield ServerSentEvent(event="runs", data=changed)
            first = False
        else:
            for row in changed:
                yield ServerSentEvent(event="run", data=row)
            for gone in seen.keys() - states.keys():
                yield ServerSentEvent(event="removed", data={"id": gone})
        seen = states
        await asyncio.sleep(1.0)
