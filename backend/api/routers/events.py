"""Live streams (server-sent events) of one run and of the run list.

A run's stream sends ``points`` (new metric points, in batches), ``episode`` (each new
episode), ``status`` (status changes, the whole run), ``progress`` (update, frames, fps after
each update) and ``end`` once the run has stopped and
everything it logged has been sent. Every event's id is the cursor ``<point id>.<episode
id>.<status>``: a client that reconnects with ``Last-Event-ID`` gets exactly what came after it,
nothing twice. Points whose update a resumed run logs again arrive again, with newer ids: the
client keeps the latest value per (key, update).

Every stream of one run (and every run-list stream) is fed by one shared database poller
(feeds.py): a hundred open tabs cost the database what one does.
"""

from __future__ import annotations

from collections.abc import AsyncIterable
from typing import Literal

from fastapi import APIRouter, Depends, Header, HTTPException, Query, Request
from fastapi.sse import EventSourceResponse, ServerSentEvent

from ... import queries
from ...store import Store
from ..deps import RunId, get_store
from ..feeds import Feeds
from ..schemas import RunOut
from .runs import get_run

router = APIRouter(tags=["events"])


MAX_ID = 2**62


def _feeds(request: Request) -> Feeds:
    return request.app.state.feeds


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
    key_set = {k.strip() for k in keys.split(",") if k.strip()} if keys else None
    kind = None if episodes in ("all", "none") else episodes
    update_seen = -1

    def cursor() -> str:
        return f"{points_seen}.{episodes_seen}.{status_seen}"

    async with _feeds(request).run(run_id) as feed:
        while not await _over(request):
            version = feed.version
            if feed.gone:  # deleted while we watched
                yield ServerSentEvent(event="end", data={"status": "gone"}, id=cursor())
                return
            run, final = feed.run, feed.final  # final: everything logged is in the feed
            if run is None:  # the database could not be read yet: the poller retries
                await feed.wait(version, timeout=1.0)
                continue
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
            points, points_seen = await feed.points_after(points_seen, key_set)
            if points:
                data = [{"key": k, "update": u, "env_steps": e, "value": v}
                        for _, k, u, e, v in points]  # fmt: skip
                yield ServerSentEvent(event="points", data=data, id=cursor())
            new_episodes = []
            if episodes != "none":
                new_episodes, episodes_seen = await feed.episodes_after(episodes_seen, kind)
            for episode in new_episodes:
                yield ServerSentEvent(event="episode", data=episode, id=cursor())
            if final and feed.caught_up(points_seen, episodes_seen):
                if not points and not new_episodes:
                    yield ServerSentEvent(event="end", data={"status": run.status}, id=cursor())
                    return
            elif feed.caught_up(points_seen, episodes_seen):
                await feed.wait(version, timeout=1.0)


@router.get("/api/events", response_class=EventSourceResponse)
async def run_list_events(
    request: Request, store: Store = Depends(get_store)
) -> AsyncIterable[ServerSentEvent]:
    """``runs``: every run's live state once, then ``run`` for each run whose state changes
    (status, progress, update, fps, best val metrics) and ``removed`` for deleted ones."""
    seen: dict[int, tuple] = {}
    first = True
    async with _feeds(request).run_list() as feed:
        while not await _over(request):
            version, states = feed.version, feed.states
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
            await feed.wait(version, timeout=1.0)
