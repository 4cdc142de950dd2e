"""One database poller per live source, shared by every stream that follows it.

A run's page follows its run's stream, the runs page the run list's. Each stream polling the
database on its own made 50 open tabs cut a training run from 54 to 19 frames/s (issue 16). A
``RunFeed`` polls once for all of them, every ``POLL_SECONDS``: the run row, then the points
and episodes logged since its last poll, kept in memory (the newest ``KEEP_POINTS`` /
``KEEP_EPISODES``). A stream whose cursor lies inside that window is served from memory; one
further back (a client that reconnects after a while, or one starting from the beginning)
reads the database itself until it reaches the window. ``ListFeed`` does the same for the run
list, once a second, reading only the runs that can change.

A run's streams are woken at most every ``WAKE_SECONDS`` (what arrives in between goes out
together; a status change at once), and an idle feed wakes them every ``TICK_SECONDS`` so they
can ping: each wake-up of a hundred streams costs the training run next to the server its CPU.
Streams in the same place of the same feed share one encoding of what they send (``memo``).

Pollers run in the server's event loop, one per (loop, source), started by the first
subscriber and stopped ``IDLE_SECONDS`` after the last one leaves.
"""

from __future__ import annotations

import asyncio
import bisect
import contextlib
import json
import logging
import math
import time
import weakref
from collections.abc import AsyncIterator
from operator import itemgetter
from typing import Any

from fastapi.concurrency import run_in_threadpool

from .. import notices, queries
from ..models import Run
from ..store import Store
from .schemas import EpisodeOut

POLL_SECONDS = 0.5  # as often as streams are woken (WAKE_SECONDS)
LIST_POLL_SECONDS = 1.0
LIST_WAKE_SECONDS = 2.0  # the runs page's progress; new runs and status changes at once
KEEP_POINTS = 20_000
KEEP_EPISODES = 2_000
KEEP_NOTICES = 200
IDLE_SECONDS = 5.0
WAKE_SECONDS = 0.5
TICK_SECONDS = 5.0
POINT_BATCH = 5000  # rows per read, for the poller and for a stream catching up
EPISODE_BATCH = 200

log = logging.getLogger(__name__)


class Feed:
    """A poller task and the subscribers it wakes after each poll that found something."""

    interval = POLL_SECONDS
    wake_interval = WAKE_SECONDS

    def __init__(self, store: Store, on_idle):
        self.store = store
        self.subscribers = 0
        self.version = 0  # wake-ups that followed a change
        self.backlog = False  # the last poll read a full batch: poll again at once
        self.urgent = False  # the last poll found what streams must see at once
        self._pending = False  # a change streams have not been woken for yet
        self._polls_started = self._polls_done = 0
        self._memo_at: tuple[int, int] | None = None
        self._memo: dict = {}
        self._done = asyncio.Event()
        self._changed = asyncio.Event()
        self._woken = time.monotonic()
        self._on_idle = on_idle
        self._task = asyncio.get_running_loop().create_task(self._run())

    async def wait(self, seen: int) -> None:
        """Until a wake-up after version ``seen``: a change, the next tick (at least every
        TICK_SECONDS, so that streams can ping) or ``wake`` (a stopping server). A plain
        wait on an event: a timeout per wait (wait_for) cost a task and a timer each time."""
        if self.version == seen:
            await self._changed.wait()

    def memo(self) -> dict | None:
        """A dict for results that depend only on the feed's state (encoded events for a
        cursor), shared by its streams until the next poll or wake-up; None during a poll,
        when the feed is half updated."""
        if self._polls_started != self._polls_done:
            return None
        at = (self._polls_done, self.version)
        if self._memo_at != at:
            self._memo_at, self._memo = at, {}
        return self._memo

    async def fresh(self) -> None:
        """Until a poll that started after now is in: a stream joining a running feed may hold
        a cursor newer than the feed's last poll (e.g. from a /metrics read just before)."""
        target = self._polls_started + 1
        while self._polls_done < target:
            await self._done.wait()

    def _wake(self, changed: bool = True) -> None:
        if changed:
            self.version += 1
            self._pending = False
        self._woken = time.monotonic()
        event, self._changed = self._changed, asyncio.Event()
        event.set()

    async def poll(self) -> bool:
        """Read what is new; True if something changed (subscribers are woken)."""
        raise NotImplementedError

    async def _run(self) -> None:
        idle_since, failures = None, 0
        while True:
            self._polls_started += 1
            try:
                changed = await self.poll()
                failures = 0
            except Exception:  # the database is away: streams wait, the poller retries
                failures += 1
                log.warning("live feed poll failed (%d in a row)", failures, exc_info=failures == 1)
                changed, self.backlog = False, False
            self._polls_done += 1
            done, self._done = self._done, asyncio.Event()
            done.set()
            self._pending |= changed
            since = time.monotonic() - self._woken
            if self._pending and (self.urgent or since >= self.wake_interval):
                self._wake(True)
            elif since >= TICK_SECONDS:
                self._wake(False)
            if self.subscribers == 0:
                idle_since = idle_since or time.monotonic()
                if time.monotonic() - idle_since > IDLE_SECONDS:
                    self._on_idle(self)
                    return
            else:
                idle_since = None
            if not self.backlog:
                await asyncio.sleep(self.interval * min(1 + failures, 8))

    def wake(self) -> None:
        """Wake every stream now (the server is stopping: they notice and end)."""
        self._wake(False)

    def stop(self) -> None:
        self._task.cancel()
        self._wake(False)  # nobody is left waiting for a poll that will not come


class RunFeed(Feed):
    """One run: its row, and its newest points and episodes in id order."""

    def __init__(self, store: Store, run_id: int, on_idle):
        self.run_id = run_id
        self.run: Run | None = None
        self.gone = False  # the run was deleted
        self.final = False  # it stopped and everything it logged is below the heads
        # Points (id, key, update, env_steps, value) and episodes (id, kind, json) with ids
        # above the floors; everything of this run at or below a floor is in the database.
        self.points: list[tuple] = []
        self.episodes: list[tuple[int, str, str]] = []  # JSON, encoded once for all streams
        self.point_floor = self.point_head = 0
        self.episode_floor = self.episode_head = 0
        super().__init__(store, on_idle)

    async def poll(self) -> bool:
        # One trip to a request thread for all of it: each trip wakes the event loop, and
        # on 2 cores every wake-up that preempts training costs it (issue 16).
        run, restart_heads, points, episodes = await run_in_threadpool(self._read)
        if run is None:
            self.gone = self.final = self.urgent = True
            return True
        restart = restart_heads is not None
        if restart:
            # At the start, and whenever the status changes (a resume truncates what came
            # after its checkpoint), the window restarts empty at the newest ids.
            self.points, self.episodes = [], []
            self.point_floor = self.point_head = restart_heads[0]
            self.episode_floor = self.episode_head = restart_heads[1]
        moved = (run.update, run.phase, run.stalled_at)
        changed = restart or moved != (self.run.update, self.run.phase, self.run.stalled_at)
        self.run = run
        if points:
            self.points += points
            self.point_head = points[-1][0]
        if episodes:
            self.episodes += episodes
            self.episode_head = episodes[-1][0]
        self._trim()
        self.backlog = len(points) == POINT_BATCH or len(episodes) == EPISODE_BATCH
        self.final = run.status in queries.TERMINAL and not self.backlog
        self.urgent = restart or self.final  # a status change, or the last rows: at once
        return changed or bool(points) or bool(episodes) or self.final

    def _read(self):
        """In a request thread: the run row, the window's new heads if it restarts (else
        None), the points and episodes (encoded) after the heads. Reads the feed, changes
        nothing: the event loop applies it, so that streams never see it half done (only
        ``poll`` changes the heads, so those read here are still the feed's then)."""
        store, run_id = self.store, self.run_id
        # The status before the rows: a run seen as stopped has logged everything below.
        run = store.get_run(run_id)
        if run is None:
            return None, None, [], []
        restart_heads = None
        point_head, episode_head = self.point_head, self.episode_head
        if self.run is None or run.status != self.run.status:
            points, episodes = _last_ids(store)
            point_head, episode_head = max(point_head, points), max(episode_head, episodes)
            restart_heads = (point_head, episode_head)
        points = queries.points_after(store, run_id, point_head, None, POINT_BATCH)
        episodes = queries.episodes_after(store, run_id, episode_head, None, EPISODE_BATCH)
        return run, restart_heads, points, [(e.id, e.kind, _episode_json(e)) for e in episodes]

    def _trim(self) -> None:
        if len(self.points) > KEEP_POINTS:
            cut = len(self.points) - KEEP_POINTS // 2
            self.point_floor = self.points[cut - 1][0]
            del self.points[:cut]
        if len(self.episodes) > KEEP_EPISODES:
            cut = len(self.episodes) - KEEP_EPISODES // 2
            self.episode_floor = self.episodes[cut - 1][0]
            del self.episodes[:cut]

    async def points_after(self, after: int, keys: set[str] | None) -> tuple[list[tuple], int]:
        """Points of this run newer than id ``after`` (only ``keys``), and the new cursor."""
        if after >= self.point_floor:  # the window is in id order: start at the first newer
            window = self.points[bisect.bisect_right(self.points, after, key=_id) :]
            new = window if keys is None else [p for p in window if p[1] in keys]
            return new, max(after, self.point_head)
        floor = self.point_floor  # read before the database: below it, the database has all
        rows = await run_in_threadpool(
            queries.points_after,
            self.store,
            self.run_id,
            after,
            sorted(keys) if keys is not None else None,
            POINT_BATCH,
        )
        cursor = rows[-1][0] if rows else after
        if len(rows) < POINT_BATCH:  # caught up with the database: the window goes on from here
            cursor = max(cursor, floor)
        return rows, cursor

    async def episodes_after(self, after: int, kind: str | None) -> tuple[list[str], int]:
        """Episodes (as EpisodeOut JSON) newer than id ``after`` (only ``kind``), the new cursor."""
        if after >= self.episode_floor:
            window = self.episodes[bisect.bisect_right(self.episodes, after, key=_id) :]
            new = [j for _, k, j in window if kind is None or k == kind]
            return new, max(after, self.episode_head)
        floor = self.episode_floor
        rows = await run_in_threadpool(
            queries.episodes_after, self.store, self.run_id, after, kind, EPISODE_BATCH
        )
        cursor = rows[-1].id if rows else after
        if len(rows) < EPISODE_BATCH:
            cursor = max(cursor, floor)
        return [_episode_json(e) for e in rows], cursor

    def in_window(self, points: int, episodes: int) -> bool:
        """Cursors the feed serves from memory (no database read, so no wait)."""
        return points >= self.point_floor and episodes >= self.episode_floor

    def caught_up(self, points: int, episodes: int) -> bool:
        return points >= self.point_head and episodes >= self.episode_head


class ListFeed(Feed):
    """Every run's live state (queries.STATE_FIELDS). Its streams are woken at once when a run
    appears, goes or changes status, and for progress (update, frames/s, phase) at most every
    LIST_WAKE_SECONDS: a runs page shows bars and ETAs, and each wake-up writes to every open
    runs page (issue 16). The poll reads only the runs that can change while the stopped ones'
    fingerprint stays the same (queries.run_states)."""

    interval = LIST_POLL_SECONDS
    wake_interval = LIST_WAKE_SECONDS

    def __init__(self, store: Store, on_idle):
        self.states: dict[int, tuple] = {}
        self.rows: dict[int, str] = {}  # each run's state_row as JSON, encoded once for all
        self.changed: list[int] = []  # the runs the last changing wake-up was for
        self.removed: list[int] = []
        self._stopped: tuple | None = None  # the stopped runs' fingerprint, as last read
        self._since_changed: set[int] = set()  # since that wake-up
        self._since_removed: set[int] = set()
        super().__init__(store, on_idle)

    async def poll(self) -> bool:
        stopped, states, whole = await run_in_threadpool(
            queries.run_states, self.store, self._stopped
        )
        self._stopped, self.urgent = stopped, False
        old = self.states
        if not whole:  # the stopped runs were not read: they are as the last poll saw them
            states = {i: st for i, st in old.items() if st[0] in queries.TERMINAL} | states
        changed = [i for i, state in states.items() if old.get(i) != state]
        removed = [i for i in old if i not in states]
        if not changed and not removed:
            return False
        # A new run, a status change or a removal goes out at once; progress can wait.
        status_changed = any(i not in old or old[i][0] != states[i][0] for i in changed)
        self.urgent = bool(removed) or status_changed
        for i in changed:
            self.rows[i] = to_json(queries.state_row(i, states[i]))
        for i in removed:
            self.rows.pop(i, None)
        self.states = states
        self._since_changed.difference_update(removed)
        self._since_removed.difference_update(changed)  # an id in use again (SQLite reuses)
        self._since_changed.update(changed)
        self._since_removed.update(removed)
        return True

    def _wake(self, changed: bool = True) -> None:
        if changed:  # what streams at the last version get: what came since the wake-up before
            self.changed, self.removed = sorted(self._since_changed), sorted(self._since_removed)
            self._since_changed, self._since_removed = set(), set()
        super()._wake(changed)


class NoticeFeed(Feed):
    """The events of the notifications table (notices.py), newest KEEP_NOTICES, for the
    dashboard's toasts: one poll a second for every open tab."""

    interval = LIST_POLL_SECONDS
    wake_interval = 0.0  # an event goes out at once

    def __init__(self, store: Store, configured: bool, on_idle):
        self.configured = configured
        self.head: int | None = None  # the newest id seen; None before the first poll
        self.notices: list[tuple[int, str]] = []  # (id, NoticeOut JSON)
        super().__init__(store, on_idle)

    async def poll(self) -> bool:
        head, rows = await run_in_threadpool(self._read, self.head)
        first, self.head = self.head is None, head
        self.urgent = bool(rows)
        if not rows:
            return first
        self.notices = (self.notices + rows)[-KEEP_NOTICES:]
        return True

    def _read(self, head: int | None) -> tuple[int, list[tuple[int, str]]]:
        with self.store.read() as s:
            if head is None:  # the first poll starts at the newest: a new tab gets no history
                return notices.last_id(s), []
            rows = notices.after(s, head, KEEP_NOTICES)
            return (rows[-1].id if rows else head), [
                (r.id, to_json(notice_out(r, self.configured))) for r in rows
            ]

    def after(self, cursor: int) -> list[tuple[int, str]]:
        return [n for n in self.notices if n[0] > cursor]


def notice_out(row, configured: bool) -> dict:
    """A notifications row as NoticeOut's JSON."""
    p = row.payload
    return {
        "id": row.id,
        "subject": row.subject,
        "subject_id": row.subject_id,
        "event": row.event,
        "run_id": p.get("run_id"),
        "sweep_id": p.get("sweep_id"),
        "name": p.get("name", ""),
        "text": p.get("text", ""),
        "best_val_spl": p.get("best_val_spl"),
        "path": p.get("path", "/"),
        "at": p.get("at", ""),
        "delivery": notices.delivery(row, configured),
    }


_id = itemgetter(0)


def to_json(data) -> str:
    """JSON for an event, encoded once here rather than per stream by FastAPI; a non-finite
    float (no JSON for it) becomes null, as FastAPI's own encoder makes it."""
    try:
        return json.dumps(data, allow_nan=False)
    except ValueError:
        return json.dumps(_finite(data), allow_nan=False)


def _finite(data):
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: _finite(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [_finite(v) for v in data]
    return data


def _last_ids(store: Store) -> tuple[int, int]:
    return queries.last_point_id(store), queries.last_episode_id(store)


def _episode_json(episode) -> str:
    return EpisodeOut.model_validate(episode).model_dump_json()


class Feeds:
    """The live feeds of one store, per event loop (a test client may run several loops)."""

    def __init__(self, store: Store):
        self.store = store
        self._loops: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

    def _mine(self) -> dict:
        return self._loops.setdefault(asyncio.get_running_loop(), {})

    @contextlib.asynccontextmanager
    async def _subscribe(self, source, make) -> AsyncIterator[Any]:
        feeds = self._mine()
        feed = feeds.get(source)
        if feed is None:

            def forget(f, feeds=feeds):
                if feeds.get(source) is f:
                    del feeds[source]

            feed = feeds[source] = make(forget)
        feed.subscribers += 1
        try:
            await feed.fresh()
            yield feed
        finally:
            feed.subscribers -= 1

    def run(self, run_id: int):
        """``async with feeds.run(id) as feed``: follow one run."""
        return self._subscribe(("run", run_id), lambda idle: RunFeed(self.store, run_id, idle))

    def run_list(self):
        return self._subscribe("list", lambda idle: ListFeed(self.store, idle))

    def notices(self, configured: bool):
        """``async with feeds.notices(...) as feed``: follow the events (toasts)."""
        return self._subscribe("notices", lambda idle: NoticeFeed(self.store, configured, idle))

    def wake_ups(self) -> dict:
        """Changing wake-ups so far of each running feed, by source ("list", ("run", id)); for
        benchmarks (a feed that stopped and started again counts from 0)."""
        out: dict = {}
        for feeds in list(self._loops.values()):
            for source, feed in list(feeds.items()):
                out[source] = out.get(source, 0) + feed.version
        return out

    def wake_all(self) -> None:
        """Wake every stream of every loop; safe from any thread (a signal handler)."""
        for loop, feeds in list(self._loops.items()):
            for feed in list(feeds.values()):
                loop.call_soon_threadsafe(feed.wake)

    def stop_all(self) -> None:
        for feeds in list(self._loops.values()):
            for feed in list(feeds.values()):
                feed.stop()
            feeds.clear()
