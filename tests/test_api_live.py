"""End to end: the API served by uvicorn, a real worker, a smoke run followed over SSE."""

import json
import os
import subprocess
import sys
import threading
import time
from collections import Counter

import httpx
import pytest
import uvicorn
from test_dashboard import free_port
from test_worker import ROOT

from backend import queries
from backend.api.app import create_app
from backend.settings import load_settings


@pytest.fixture
def live(tmp_path, monkeypatch):
    env = {
        "AVNAV_DATABASE_URL": f"sqlite:///{tmp_path / 'experiments.db'}",
        "AVNAV_RUNS": str(tmp_path / "runs"),
        "AVNAV_HEARTBEAT_INTERVAL": "1",
        "AVNAV_TORCH_THREADS": "1",
    }
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    monkeypatch.delenv("AVNAV_TOKEN", raising=False)
    monkeypatch.setenv("AVNAV_VIEWER_PORT", "off")
    app = create_app(load_settings())
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.05)
    yield f"http://127.0.0.1:{port}", app.state.store, env
    server.should_exit = True
    thread.join(timeout=10)


def read_events(response, stop):
    """Parse an SSE stream into (event, id, data) until ``stop(events)`` says so."""
    events, fields = [], {}
    for line in response.iter_lines():
        if line == "":
            if "data" in fields:
                events.append(
                    (fields.get("event", "message"), fields.get("id"), json.loads(fields["data"]))
                )
                if stop(events):
                    return events
            fields = {}
        elif not line.startswith(":"):
            name, _, value = line.partition(":")
            fields[name] = value.removeprefix(" ")
    return events


def wait_until(done, what: str, seconds: float = 30.0) -> None:
    """Poll ``done()`` until it holds; fail naming ``what`` after ``seconds``."""
    deadline = time.monotonic() + seconds
    while not done():
        assert time.monotonic() < deadline, f"no {what} within {seconds:g} s"
        time.sleep(0.05)


def count_encodings(monkeypatch) -> Counter:
    """How many times each event is encoded (``sse``) from now on, by event name."""
    from backend.api.routers import events as events_route

    encoded = Counter()
    sse = events_route.sse

    def counted(event, data, id=None):
        encoded[event] += 1
        return sse(event, data, id)

    monkeypatch.setattr(events_route, "sse", counted)
    return encoded


def test_a_run_streams_live_and_a_reconnect_gets_the_rest_once(live, tmp_path):
    base, store, env = live
    body = {
        "preset": "smoke",
        "config": {"num_updates": 8, "eval_interval": 4, "eval_episodes": 2, "rollout_steps": 4},
    }
    r = httpx.post(f"{base}/api/runs", json=body)
    assert r.status_code == 201
    (run_id,) = r.json()["ids"]
    log = open(tmp_path / "worker.log", "w")
    worker = subprocess.Popen(
        [sys.executable, "-m", "backend", "worker", "--exit-when-idle"],
        cwd=ROOT, env={**os.environ, **env}, stdout=log, stderr=subprocess.STDOUT,
    )  # fmt: skip
    try:
        url = f"{base}/api/runs/{run_id}/events"

        def first_part_done(events):  # beta points and one episode seen while it was running
            kinds = Counter(e for e, _, _ in events)
            return kinds["episode"] >= 1 and kinds["points"] >= 2

        with httpx.Client(timeout=300) as client, client.stream("GET", url) as response:
            assert response.headers["content-type"].startswith("text/event-stream")
            first = read_events(response, first_part_done)
        assert first[0][0] == "status"
        workers = httpx.get(f"{base}/api/health").json()["workers"]
        assert len(workers) == 1 and workers[0]["max_parallel"] == 1
        last_id = first[-1][1]
        statuses_live = [d["status"] for e, _, d in first if e == "status"]
        assert "finished" not in statuses_live  # these arrived while the run was going
        headers = {"Last-Event-ID": last_id}
        with httpx.Client(timeout=300) as client, client.stream("GET", url, headers=headers) as r2:
            rest = read_events(r2, lambda events: events[-1][0] == "end")
        assert worker.wait(timeout=300) == 0
    finally:
        worker.kill()
    assert rest[-1] == ("end", rest[-1][1], {"status": "finished"})
    assert httpx.get(f"{base}/api/health").json()["workers"] == []  # it left cleanly
    events = first + rest
    points = [(p["key"], p["update"]) for e, _, d in events if e == "points" for p in d]
    assert len(points) == len(set(points))  # nothing twice
    stored = [
        (k, u) for k in queries.metric_keys(store, run_id) for u, _, _ in store.series(run_id, k)
    ]
    assert sorted(points) == sorted(stored)  # nothing lost
    betas = [u for k, u in points if k == "fusion/beta_v"]
    assert betas == list(range(1, 9))
    live_betas = [p for e, _, d in first if e == "points" for p in d if p["key"] == "fusion/beta_v"]
    assert live_betas and all(0 < p["value"] < 1 for p in live_betas)
    episodes = [d["id"] for e, _, d in events if e == "episode"]
    assert len(episodes) == len(set(episodes)) == len(store.episodes(run_id))
    assert any(e == "episode" for e, _, _ in first) and any(e == "episode" for e, _, _ in rest)
    # The run list stream starts with every run's state.
    with httpx.Client(timeout=30) as client, client.stream("GET", f"{base}/api/events") as r3:
        (snapshot,) = read_events(r3, lambda events: True)
    assert snapshot[0] == "runs" and snapshot[2][0]["status"] == "finished"
    bad = httpx.get(url, headers={"Last-Event-ID": "garbage"})
    assert bad.status_code == 422
    assert httpx.get(f"{base}/api/runs/999/events").status_code == 404


def test_many_streams_share_one_poller_and_each_gets_every_point_once(live, monkeypatch):
    """30 streams of one run: live ones from the shared window, late ones catching up from the
    database; the window is made small so that it slides past them. One poller reads for all."""
    from backend.api import feeds
    from trainer.presets import preset_config

    base, store, _ = live
    monkeypatch.setattr(feeds, "KEEP_POINTS", 40)
    monkeypatch.setattr(feeds, "POINT_BATCH", 15)
    # Woken after every poll: a 40-point window at 100 points/s would otherwise slide past
    # the live streams too between two coalesced wake-ups (the next test coalesces).
    monkeypatch.setattr(feeds.RunFeed, "wake_interval", 0.0)
    reads = Counter()
    points_after = queries.points_after

    def counted(*args, **kw):
        reads["points"] += 1
        return points_after(*args, **kw)

    monkeypatch.setattr(queries, "points_after", counted)
    (run,) = store.create_runs([preset_config("smoke")])
    url = f"{base}/api/runs/{run}/events"
    got: dict[int, list] = {}

    def follow(i: int, after: str | None):
        params = {"after": after} if after else None
        with httpx.Client(timeout=60) as c, c.stream("GET", url, params=params) as r:
            got[i] = read_events(r, lambda events: events[-1][0] == "end")

    def start(i, after=None):
        t = threading.Thread(target=follow, args=(i, after), daemon=True)
        t.start()
        return t

    threads = [start(i) for i in range(24)]
    time.sleep(1.5)  # they connect
    for u in range(1, 61):
        store.add_points(run, [(u, 16 * u, "a", float(u)), (u, 16 * u, "b", -float(u))])
        if u == 30:
            threads += [start(100 + i, "0.0.") for i in range(6)]  # late: from the beginning
        time.sleep(0.02)
    store.finish(run, "finished", update=60, env_steps=960, progress=1.0)
    for t in threads:
        t.join(timeout=60)
    want = sorted((k, u) for u in range(1, 61) for k in "ab")
    assert len(got) == 30
    for i, events in got.items():
        assert events[-1][2] == {"status": "finished"}, i
        points = [(p["key"], p["update"]) for e, _, d in events if e == "points" for p in d]
        assert sorted(points) == want and len(points) == len(want), i  # all of them, once
    # Per-stream polling read the points ~4 times a second per stream (> 24 x 12 reads here).
    # Shared, the count is the poller's reads plus the catch-up reads of streams the 40-point
    # window slid past, which depend on scheduling (up to 126 seen on 2 cores, where a bound of
    # 120 failed 4 runs in 14).
    assert reads["points"] < 24 * 12, reads


def test_streams_of_one_run_share_coalesced_wake_ups_and_one_encoding(live, monkeypatch):
    """20 streams of a run logging 10 updates a second for 6 s: each gets every point once,
    while the points events are woken about twice a second (not after every 0.25 s poll) and
    encoded once per wake-up for all streams in the same place (not once per stream)."""
    from trainer.presets import preset_config

    base, store, _ = live
    encoded = count_encodings(monkeypatch)
    (run,) = store.create_runs([preset_config("smoke")])
    url = f"{base}/api/runs/{run}/events"
    got: dict[int, list] = {}

    def follow(i: int):
        with httpx.Client(timeout=60) as c, c.stream("GET", url) as r:
            got[i] = read_events(r, lambda events: events[-1][0] == "end")

    threads = [threading.Thread(target=follow, args=(i,), daemon=True) for i in range(20)]
    for t in threads:
        t.start()
    time.sleep(1.5)  # they connect
    for u in range(1, 61):
        store.add_points(run, [(u, 16 * u, "a", float(u))])
        time.sleep(0.1)
    # A status change restarts the feed's window (a resume truncates): streams still behind
    # it would each read the rest from the database. Here they have everything first.
    time.sleep(1.0)
    store.finish(run, "finished", update=60, env_steps=960, progress=1.0)
    for t in threads:
        t.join(timeout=60)
    assert len(got) == 20
    for i, stream in got.items():
        points = [p["update"] for e, _, d in stream if e == "points" for p in d]
        assert points == list(range(1, 61)), i  # all of them, once, in order
    # Woken about twice a second: ~12 points events a stream in the 6 s (a 0.25 s poll: ~24).
    sent = sorted(sum(e == "points" for e, _, _ in stream) for stream in got.values())
    assert sent[len(sent) // 2] <= 18, sent
    # Encoded once per wake-up for the streams in the same place: far fewer encodings than
    # events sent (one per event if each stream encoded its own). A stream that fell behind
    # on a loaded machine computes its own from the database, so the bound is a share, not a
    # count (CI on 2 busy cores: 32 encodings where a quiet machine has ~12).
    assert encoded["points"] * 4 <= sum(sent), (encoded, sum(sent))


def test_the_run_list_stream_sends_changes_and_removals(live):
    from trainer.presets import preset_config

    base, store, _ = live
    a, b = store.create_runs([preset_config("smoke", seed=i) for i in range(2)])

    def follow():
        with httpx.Client(timeout=30) as c, c.stream("GET", f"{base}/api/events") as r:
            read_events(r, kept_until_removed)

    got: list = []

    def kept_until_removed(events) -> bool:  # the stream so far, for the steps below
        got[:] = events
        return has("removed")

    def has(event: str, status: str | None = None) -> bool:
        return any(e == event and (status is None or d["status"] == status) for e, _, d in got)

    thread = threading.Thread(target=follow, daemon=True)
    thread.start()
    # Each step once the stream has shown the one before (fixed sleeps raced its 1 s polls).
    wait_until(lambda: has("runs"), "first event")
    store.finish(a, "finished", update=3, env_steps=48, progress=1.0)
    wait_until(lambda: has("run", "finished"), "finished event")
    store.request_cancel(b)
    wait_until(lambda: has("run", "cancelled"), "cancelled event")
    store.delete(b)
    thread.join(timeout=30)
    assert got[0][0] == "runs" and {r["id"] for r in got[0][2]} == {a, b}
    changes = [d for e, _, d in got if e == "run"]
    assert [(d["id"], d["status"]) for d in changes] == [(a, "finished"), (b, "cancelled")]
    assert changes[0]["update"] == 3
    assert got[-1][0] == "removed" and got[-1][2] == {"id": b}


def test_the_run_list_holds_back_progress_but_not_new_runs_or_status_changes(live, monkeypatch):
    """Every wake-up of the run list writes to every open runs page: progress waits for the
    next LIST_WAKE_SECONDS (here 30 s), a new run or a status change goes out at the next poll
    with the newest state of every run (nothing held back is lost)."""
    from backend.api import feeds
    from trainer.presets import preset_config

    monkeypatch.setattr(feeds.ListFeed, "wake_interval", 30.0)
    base, store, _ = live
    (run,) = store.create_runs([preset_config("smoke")])
    assert store.claim("w").id == run
    got: list = []
    so_far: list = []  # the stream's events as they come

    def until_finished(e) -> bool:
        so_far[:] = e
        return e[-1][0] == "run" and e[-1][2]["id"] == run and e[-1][2]["status"] == "finished"

    def follow():
        with httpx.Client(timeout=60) as c, c.stream("GET", f"{base}/api/events") as r:
            got.extend(read_events(r, until_finished))
            got.append(("end", None, time.monotonic()))

    thread = threading.Thread(target=follow, daemon=True)
    thread.start()
    wait_until(lambda: bool(so_far), "first event")  # the run, running
    began = time.monotonic()
    for u in range(1, 21):  # 4 s of progress: held back
        store.heartbeat(run, "w", update=u)
        time.sleep(0.2)
    (new,) = store.create_runs([preset_config("smoke", seed=1)])
    # The new run goes out at the next poll, with run's progress (update 20): waited for, not
    # slept on (a late poll would carry the finish too, in id order).
    wait_until(lambda: any(e == "run" and d["id"] == new for e, _, d in so_far), "new run")
    stopped = time.monotonic()
    store.finish(run, "finished", update=21, progress=1.0)
    thread.join(timeout=30)
    assert got[0][0] == "runs" and [r["id"] for r in got[0][2]] == [run]
    changes = [d for e, _, d in got if e == "run"]
    assert [(d["id"], d["status"], d["update"]) for d in changes] == [
        (run, "running", 20), (new, "queued", 0), (run, "finished", 21),
    ]  # fmt: skip
    assert got[-1][2] - stopped < 5.0 and stopped - began > 4.0


def test_runs_pages_opening_together_share_their_first_event(live, monkeypatch):
    """A dozen runs pages opening at once (a server's tabs reconnecting) each get every run,
    from one encoding of the list, not one each (~200 kB apiece for 1,000 runs)."""
    from trainer.presets import preset_config

    base, store, _ = live
    ids = store.create_runs([preset_config("smoke", seed=i) for i in range(5)])
    encoded = count_encodings(monkeypatch)
    firsts: list = []

    def follow(until_first: bool):
        with httpx.Client(timeout=30) as c, c.stream("GET", f"{base}/api/events") as r:
            events = read_events(r, lambda events: until_first or len(events) > 1)
            if until_first:
                firsts.append(events[0])

    keeper = threading.Thread(target=follow, args=(False,), daemon=True)
    keeper.start()  # the feed is running before the others open
    time.sleep(1.5)
    threads = [threading.Thread(target=follow, args=(True,), daemon=True) for _ in range(12)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    store.request_cancel(ids[0])  # a change: the keeper's second event, and it leaves
    keeper.join(timeout=30)
    assert len(firsts) == 12
    for event, _, data in firsts:
        assert event == "runs" and sorted(r["id"] for r in data) == sorted(ids)
    # One for the keeper, one for the twelve (more if polls fell between their openings, as on
    # a loaded machine): far fewer than one each (13 without sharing).
    assert encoded["runs"] * 2 <= len(firsts) + 1, encoded
