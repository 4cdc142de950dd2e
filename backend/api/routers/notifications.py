"""The events of runs and sweeps (finished, failed, stalled: backend/notices.py), for the
dashboard's toasts and desktop notifications: a list, and a live stream of new ones."""

from __future__ import annotations

from collections.abc import AsyncIterator

from fastapi import APIRouter, Depends, Header, HTTPException, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import StreamingResponse

from ... import notices
from ...settings import Settings
from ...store import Store
from ..deps import MAX_ID, get_settings, get_store
from ..feeds import notice_out, to_json
from ..schemas import NoticeOut
from .events import SSE_DOC, event_stream, sse

router = APIRouter(prefix="/api", tags=["notifications"])


def _read(store: Store, after: int, limit: int, configured: bool) -> list[dict]:
    with store.read() as s:
        return [notice_out(r, configured) for r in notices.after(s, after, limit)]


@router.get("/notifications", response_model=list[NoticeOut])
def list_notifications(
    store: Store = Depends(get_store),
    settings: Settings = Depends(get_settings),
    after: int = Query(0, ge=0, le=MAX_ID, description="only events with a greater id"),
    limit: int = Query(50, ge=1, le=500),
):
    """Events oldest first, after the id ``after``; each says how far its delivery to
    AVNAV_NOTIFY got."""
    return _read(store, after, limit, bool(settings.notify))


def _cursor(last_event_id: str, after: int | None) -> int | None:
    if last_event_id:  # digits (the header's pattern)
        if int(last_event_id) > MAX_ID:
            raise HTTPException(422, f"Last-Event-ID {last_event_id[:40]!r}: expected an event id")
        return int(last_event_id)
    return after


@router.get(
    "/notifications/events", response_class=StreamingResponse, responses=SSE_DOC
)  # fmt: skip
async def notification_events(
    request: Request,
    settings: Settings = Depends(get_settings),
    last_event_id: str = Header("", max_length=20, pattern=r"^[0-9]*$"),
    after: int | None = Query(None, ge=0, le=MAX_ID, description="start after this event id"),
) -> StreamingResponse:
    """``notice`` (a NoticeOut) for every event after the cursor (``Last-Event-ID`` or
    ``after``); with neither, from now on: first ``head`` ({id}: the newest event's id, which
    is also the event's id, so a reconnect resumes from there), then the new ones."""
    start = _cursor(last_event_id, after)
    configured = bool(settings.notify)
    store: Store = request.app.state.store

    async def chunks(feed) -> AsyncIterator[tuple[bytes, int | None]]:
        cursor = start
        while True:
            version = feed.version
            if feed.head is None:  # the database could not be read yet: the poller retries
                yield b"", version
                continue
            if cursor is None:  # from now on: say where that is (the client's cursor)
                cursor = feed.head
                yield sse("head", to_json({"id": cursor}), str(cursor)), None
            oldest = feed.notices[0][0] if feed.notices else feed.head + 1
            behind = cursor < oldest - 1
            if behind:  # a reconnect from before the feed's window: from the database
                rows = await run_in_threadpool(_read, store, cursor, 100, configured)
                new = [(r["id"], to_json(r)) for r in rows if r["id"] < oldest]
                if not new:
                    cursor, behind = oldest - 1, False
            else:
                new = feed.after(cursor)
            if new:
                cursor = new[-1][0]
            chunk = b"".join(sse("notice", data, str(i)) for i, data in new)
            yield chunk, (None if behind else version)

    return event_stream(request, request.app.state.feeds.notices(configured), chunks)
