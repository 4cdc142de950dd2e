"""Live streams (server-sent events) of one run and of the run list.

A run's stream sends ``points`` (new metric points, in batches), ``episode`` (each new
episode), ``status`` (status changes, the whole run), ``progress`` (update, frames, progress,
fps, ``eta_seconds`` and ``phase`` after each update or change of phase) and ``end`` once
the run has stopped and everything it logged has been sent. Every event's id is the cursor
``<point id>.<episode id>.<status>``: a client that reconnects with ``Last-Event-ID`` gets
exactly what came after it, nothing twice. Points whose update a resumed run logs again
arrive again, with newer ids: the client keeps the latest value per (key, update).

Every stream of one run (and every run-list stream) is fed by one shared database poller
(feeds.py): a hundred open tabs cost the database what one does. The events of one wake-up go
out together in one write, not through FastAPI's per-event SSE path (two queues and a timer
for every event); an idle stream gets a ``: ping`` comment every ``PING_SECONDS`` so proxies
keep it open and a vanished client is noticed.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator
from typing import Literal

from fastapi import APIRouter, Depends, Header, HTTPException, Query, Request
from fastapi.responses import StreamingResponse
from fastapi.sse import KEEPALIVE_COMMENT, format_sse_event

from ... import queries
from ...store import Store
from ..deps import CURSOR, MAX_ID, MAX_KEYS, MetricKey, RunId, get_store
from ..feeds import Feeds, to_json
from ..schemas import RunOut
from .runs import get_run

router = APIRouter(tags=["events"])
PING_SECONDS = 15.0
SSE_DOC = {200: {"content": {"text/event-stream": {}}, "description": "server-sent events"}}


def _feeds(request: Request) -> Feeds:
    return request.app.state.feeds


def _closing(request: Request) -> bool:
    """The server is stopping: its streams end so that it can stop at once (a client
    reconnects with its cursor and misses nothing). A client that leaves is noticed by the
    response itself, which then cancels the stream."""
    return request.app.state.closing.is_set()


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
            f"Last-Event-ID {value!r}: expected <point id>.<episode id>.<status>, ids 0..10^18",
        ) from None


def stream_start(
    run_id: RunId,
    store: Store = Depends(get_store),
    # Not nullable: a header has no null (schemathesis sends the word), '' is no cursor.
    last_event_id: str = Header("", max_length=200, pattern=CURSOR),
    after: str | None = Query(
        None,
        max_length=200,
        pattern=CURSOR,
        description="start after this cursor (Last-Event-ID wins)",
    ),
) -> tuple[int, int, str]:
    """Checked before the stream starts, so a bad id or cursor is a plain 404 / 422."""
    get_run(store, run_id)
    return parse_cursor(last_event_id or after)


def sse(event: str, data: str, id: str | None = None) -> bytes:
    """One event (``data``: JSON) in the text/event-stream format."""
    return format_sse_event(data_str=data, event=event, id=id)


def event_stream(request: Request, subscription, chunks) -> StreamingResponse:
    """A live stream's response: within ``subscription`` (a feed), ``chunks(feed)`` yields
    (the events one wake-up sends, b'' for none; the feed version to sleep on, None to go
    on at once) until it returns; an idle stream pings, a stopping server ends it."""

    async def events() -> AsyncIterator[bytes]:
        async with subscription as feed:
            last = time.monotonic()
            async for chunk, version in chunks(feed):
                if chunk:
                    yield chunk
                    last = time.monotonic()
                elif time.monotonic() - last > PING_SECONDS:
                    yield KEEPALIVE_COMMENT
                    last = time.monotonic()
                if _closing(request):
                    return
                if version is not None:
                    await feed.wait(version)
                else:  # on at once, but through the event loop: a stream that went on at once
                    await asyncio.sleep(0)  # without a real wait froze every other client

    headers = {"Cache-Control": "no-cache", "X-Accel-Buffering": "no"}  # no proxy buffering
    return StreamingResponse(events(), media_type="text/event-stream", headers=headers)


@router.get("/api/runs/{run_id}/events", response_class=StreamingResponse, responses=SSE_DOC)
async def run_events(
    run_id: RunId,
    request: Request,
    store: Store = Depends(get_store),
    start: tuple[int, int, str] = Depends(stream_start),
    keys: str | None = Query(None, max_length=2000, description="only these metric keys: a,b"),
    key: list[MetricKey] = Query([], description="only this metric key, once per key (any key)"),
    episodes: Literal["all", "eval", "train", "none"] = Query(
        "all", description="which episodes to send"
    ),
) -> StreamingResponse:
    """``after`` (or ``Last-Event-ID``) skips what a client already has, e.g. the cursor
    ``<last_point_id>.<last episode id>.`` of a /metrics and /episodes fetch."""
    key_set = {k.strip() for k in keys.split(",") if k.strip()} if keys else None  # None: all
    if key:
        key_set = (key_set or set()) | set(key)
    if key_set is not None and len(key_set) > MAX_KEYS:
        raise HTTPException(409, f"{len(key_set)} metric keys: at most {MAX_KEYS} in one request")
    kind = None if episodes in ("all", "none") else episodes

    group = (frozenset(key_set) if key_set is not None else None, episodes)

    async def step(feed, state: tuple[int, int, str, tuple]):
        """From cursor ``state`` (points, episodes, status, (update, phase, stalled) seen): the
        events, the new state, the feed version to wait after (None: on at once), whether it
        ended."""
        points_seen, episodes_seen, status_seen, update_seen = state

        def cursor() -> str:
            return f"{points_seen}.{episodes_seen}.{status_seen}"

        version = feed.version
        if feed.gone:  # deleted while we watched
            return sse("end", to_json({"status": "gone"}), cursor()), state, None, True
        run, final = feed.run, feed.final  # final: everything logged is in the feed
        if run is None:  # the database could not be read yet: the poller retries
            return b"", state, version, False
        out = []
        if run.status != status_seen:
            status_seen, update_seen = run.status, (run.update, run.phase, run.stalled_at)
            out.append(sse("status", RunOut.of(run).model_dump_json(), cursor()))
        elif (run.update, run.phase, run.stalled_at) != update_seen:
            update_seen = (run.update, run.phase, run.stalled_at)
            progress = {
                k: getattr(run, k) for k in ("update", "env_steps", "progress", "fps", "phase")
            }
            progress["eta_seconds"] = queries.eta_seconds(run.status, run.eta_seconds)
            progress["stalled_at"] = queries.iso_utc(run.stalled_at)
            out.append(sse("progress", to_json(progress), cursor()))
        points, points_seen = await feed.points_after(points_seen, key_set)
        if points:
            data = [{"key": k, "update": u, "env_steps": e, "value": v}
                    for _, k, u, e, v in points]  # fmt: skip
            out.append(sse("points", to_json(data), cursor()))
        new_episodes = []
        if episodes != "none":
            new_episodes, episodes_seen = await feed.episodes_after(episodes_seen, kind)
        out += [sse("episode", e, cursor()) for e in new_episodes]
        state = (points_seen, episodes_seen, status_seen, update_seen)
        # A stream without episodes never moves its episode cursor: it is caught up with
        # them whatever the feed holds (else it went on at once forever: issue 39).
        caught_up = feed.caught_up(
            points_seen, episodes_seen if episodes != "none" else feed.episode_head
        )
        if final and caught_up and not points and not new_episodes:
            out.append(sse("end", to_json({"status": run.status}), cursor()))
            return b"".join(out), state, None, True
        # Catching up (from the database) or draining the last rows: on at once.
        return b"".join(out), state, (version if caught_up and not final else None), False

    async def chunks(feed) -> AsyncIterator[tuple[bytes, int | None]]:
        """(events to send, the feed version to wait after: None to go on at once)."""
        state = (*start, (-1, None, None))
        while True:
            # Streams in the same place (most: every caught-up one) share one result; one
            # that reads the database (behind the feed's window) computes its own.
            seen_episodes = state[1] if episodes != "none" else feed.episode_floor
            memo = feed.memo() if feed.in_window(state[0], seen_episodes) else None
            result = memo.get((group, state)) if memo is not None else None
            if result is None:
                result = await step(feed, state)
                if memo is not None:
                    memo[group, state] = result
            chunk, state, version, ended = result
            yield chunk, version
            if ended:
                return

    return event_stream(request, _feeds(request).run(run_id), chunks)


def _list_changes(feed, changed: list[int], removed: list[int]) -> bytes:
    # A run the feed has dropped since (a later poll) goes out as removed with the next one.
    out = [sse("run", feed.rows[i]) for i in changed if i in feed.rows]
    out += [sse("removed", to_json({"id": i})) for i in removed]
    return b"".join(out)


@router.get("/api/events", response_class=StreamingResponse, responses=SSE_DOC)
async def run_list_events(request: Request) -> StreamingResponse:
    """``runs``: every run's live state once, then ``run`` for each run whose state changes
    (status, progress, update, fps, best val metrics) and ``removed`` for deleted ones."""

    async def chunks(feed) -> AsyncIterator[tuple[bytes, int]]:
        seen, known = feed.version, set(feed.rows)
        # Every runs page opening at the same feed state gets the same first event (all the
        # runs: ~200 kB for 1,000), encoded once for them.
        memo = feed.memo()
        first = memo.get("runs") if memo is not None else None
        if first is None:
            first = sse("runs", f"[{','.join(feed.rows.values())}]")
            if memo is not None:
                memo["runs"] = first
        yield first, seen
        while True:
            if feed.version == seen:
                yield b"", seen
                continue
            if feed.version == seen + 1:  # the usual case: what came since the wake-up before
                # ... the same for every stream that saw the last one: encoded once for all.
                memo = feed.memo()
                chunk = memo.get(("next", seen)) if memo is not None else None
                if chunk is None:
                    chunk = _list_changes(feed, feed.changed, feed.removed)
                    if memo is not None:
                        memo["next", seen] = chunk
            else:  # it missed a wake-up (a slow client): everything again
                chunk = _list_changes(feed, list(feed.rows), list(known - feed.rows.keys()))
            seen, known = feed.version, set(feed.rows)
            yield chunk, seen

    return event_stream(request, _feeds(request).run_list(), chunks)
