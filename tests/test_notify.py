"""Notifications (issue 44): every finished / failed / stalled event of a run or a sweep is one
row, delivered once to each AVNAV_NOTIFY target however many notifiers (workers) run; a target
that is down or slow is retried, then given up and logged, without holding anyone up."""

import json
import os
import subprocess
import sys
import threading
import time
from datetime import timedelta
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest
from sqlalchemy import select
from test_api_live import live  # noqa: F401 (a fixture)

from backend.models import Notification, utcnow
from backend.notify import Notifier, targets
from backend.store import Store
from trainer.presets import preset_config

ROOT = Path(__file__).resolve().parents[1]
# What every run event's body carries (docs/TRACKING.md, "Notifications").
RUN_FIELDS = {"subject", "event", "run_id", "name", "sweep_id", "status", "update", "num_updates",
              "best_val_spl", "error", "at", "path", "text", "url", "notification_id"}  # fmt: skip


class Hooks:
    """A local webhook receiver (http.server in a thread): the JSON bodies it got."""

    def __init__(self, delay_s: float = 0.0, status: int = 200):
        self.bodies: list[dict] = []
        hooks = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self):
                body = self.rfile.read(int(self.headers["Content-Length"]))
                if delay_s:
                    time.sleep(delay_s)
                hooks.bodies.append(json.loads(body))
                self.send_response(status)
                self.end_headers()

            def log_message(self, *args):
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/hook"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def events(self) -> list[tuple]:
        return sorted((b["subject"], b.get("run_id") or b.get("sweep_id"), b["event"])
                      for b in self.bodies)  # fmt: skip

    def close(self):
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def hooks():
    h = Hooks()
    yield h
    h.close()


def dead_url() -> str:
    """A port nothing listens on (bound, then closed)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"http://127.0.0.1:{s.getsockname()[1]}/hook"


def sweep_of_two(store: Store) -> list[int]:
    configs = [preset_config("smoke", seed=i) for i in range(2)]
    sweep = {"base_config": {}, "grid": {}, "seeds": 2}
    return store.create_runs(configs, name="pair", sweep=sweep)


def test_each_event_is_one_row_and_two_notifiers_deliver_it_once(db_url, hooks):
    store = Store(db_url)
    a, b = sweep_of_two(store)
    run_a = store.claim("w1/1")
    run_b = store.claim("w2/1")
    assert {run_a.id, run_b.id} == {a, b}
    store.add_checkpoint(a, 2, 32, "/x.pt", {"val/spl": 0.25}, owner="w1/1")
    since = utcnow() - timedelta(seconds=90)
    assert store.mark_stalled(b, "w2/1", since, 90.0)
    assert not store.mark_stalled(b, "w2/1", since, 90.0)  # marked already: no second event
    assert not store.mark_stalled(a, "w2/1", since, 90.0)  # not w2's run
    assert [r.id for r in store.stalled_runs()] == [b]
    store.finish(a, "finished", progress=1.0)
    store.finish(b, "failed", error="Traceback (most recent call last):\n...\nRuntimeError: boom")
    assert store.stalled_runs() == []  # an end clears the mark
    with store.read() as s:
        rows = list(s.scalars(select(Notification).order_by(Notification.id)))
    assert [(r.subject, r.subject_id, r.event) for r in rows] == [
        ("run", b, "stalled"), ("run", a, "finished"), ("run", b, "failed"), ("sweep", 1, "failed"),
    ]  # fmt: skip
    # Two notifiers (two workers) on one database, at once: each event is sent once.
    notifiers = [Notifier(store, [hooks.url], "http://lab.example:8000", f"w{i}") for i in (1, 2)]
    threads = [threading.Thread(target=n.deliver_due) for n in notifiers for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert hooks.events() == sorted(
        [
            ("run", b, "stalled"),
            ("run", a, "finished"),
            ("run", b, "failed"),
            ("sweep", 1, "failed"),
        ]
    )
    by_event = {(x["subject"], x["event"]): x for x in hooks.bodies}
    finished = by_event["run", "finished"]
    assert RUN_FIELDS <= finished.keys()
    assert finished["run_id"] == a and finished["name"].startswith("pair")
    assert finished["best_val_spl"] == 0.25 and "best val SPL 0.250" in finished["text"]
    assert finished["url"] == f"http://lab.example:8000/#/run/{a}"
    assert by_event["run", "failed"]["error"] == "RuntimeError: boom"
    assert "stalled at update 0 (no progress for 90 s)" in by_event["run", "stalled"]["text"]
    sweep = by_event["sweep", "failed"]
    assert (sweep["runs"], sweep["finished"], sweep["failed"]) == (2, 1, 1)
    assert sweep["best_val_spl"] == 0.25
    with store.read() as s:
        assert all(r.delivered_at is not None for r in s.scalars(select(Notification)))
    assert notifiers[0].deliver_due() == 0  # nothing left to send


def test_a_dead_and_a_slow_webhook_are_retried_then_given_up(tmp_path, hooks, capsys):
    store = Store(f"sqlite:///{tmp_path / 'e.db'}")
    (run_id,) = store.create_runs([preset_config("smoke")], name="lonely")
    store.claim("w/1")
    store.finish(run_id, "finished", progress=1.0)
    # Times with room for a loaded machine: the working hook has 2 s to answer, the slow one
    # takes 5 s, and the back-off (4 s) outlasts a pause between two calls.
    slow = Hooks(delay_s=5.0)
    try:
        n = Notifier(store, [dead_url(), slow.url, hooks.url], "http://127.0.0.1:8000", "w",
                     tries=2, backoff_s=4.0, timeout_s=2.0)  # fmt: skip
        assert n.deliver_due() == 1
        assert len(hooks.bodies) == 1  # the working target is reached at the first try
        with store.read() as s:
            row = s.scalars(select(Notification)).one()
        assert row.delivered_at is None and row.tries == 1 and row.done == [2]
        assert row.next_at > utcnow()  # backs off before trying again
        assert n.deliver_due() == 0
        time.sleep(max(0.0, (row.next_at - utcnow()).total_seconds()) + 0.1)
        assert n.deliver_due() == 1
        assert len(hooks.bodies) == 1  # a target reached is not sent it again
        with store.read() as s:
            row = s.scalars(select(Notification)).one()
        assert row.given_up_at is not None and row.tries == 2
        assert "ConnectError" in row.error and "ReadTimeout" in row.error
        assert "/hook" not in row.error  # URLs are logged without their paths (tokens)
        out = capsys.readouterr().out
        assert f"Run {run_id} 'lonely' finished" in out and "undelivered after 2 tries" in out
        assert n.deliver_due() == 0
    finally:
        slow.close()


def test_bad_notify_urls_are_refused_with_one_line(monkeypatch):
    from backend.settings import load_settings

    monkeypatch.setenv("AVNAV_NOTIFY", "hooks.example.com/x")
    with pytest.raises(ValueError, match="is not a URL"):
        load_settings()
    with pytest.raises(ValueError, match="neither an http"):
        targets(["nosuchscheme://x"])
    assert [t.webhook for t in targets(["https://h.example/x", "ntfy://topic"])] == [True, False]
    monkeypatch.setenv("AVNAV_PUBLIC_URL", "lab.example")
    monkeypatch.setenv("AVNAV_NOTIFY", "")
    with pytest.raises(ValueError, match="must start with http"):
        load_settings()


def test_two_workers_send_one_webhook_per_event(tmp_path, hooks):
    """Two `avnav worker` processes, two runs of a sweep (one each): one webhook for each
    run's end and one for the sweep's, none twice."""
    env = {
        **os.environ,
        "AVNAV_DATABASE_URL": f"sqlite:///{tmp_path / 'experiments.db'}",
        "AVNAV_RUNS": str(tmp_path / "runs"),
        "AVNAV_HEARTBEAT_INTERVAL": "0.5",
        "AVNAV_TORCH_THREADS": "1",
        "AVNAV_NOTIFY": hooks.url,
    }
    subprocess.run([sys.executable, "-m", "backend", "submit", "--preset", "smoke", "--seeds",
                    "2", "--set", "num_updates=2"], cwd=ROOT, env=env, check=True,
                   capture_output=True)  # fmt: skip
    logs = [open(tmp_path / f"w{i}.log", "w") for i in (1, 2)]
    workers = [
        subprocess.Popen([sys.executable, "-m", "backend", "worker", "--exit-when-idle"],
                         cwd=ROOT, env=env, stdout=f, stderr=subprocess.STDOUT)
        for f in logs
    ]  # fmt: skip
    for w in workers:
        assert w.wait(timeout=300) == 0
    store = Store(env["AVNAV_DATABASE_URL"])
    assert [r.status for r in store.list_runs()] == ["finished"] * 2
    # A worker sends what is due before it exits: all four are in.
    assert hooks.events() == [("run", 1, "finished"), ("run", 2, "finished"),
                              ("sweep", 1, "finished")]  # fmt: skip
    assert all(b["url"].startswith("http://127.0.0.1:8000/#/") for b in hooks.bodies)


def test_the_dashboard_lists_and_streams_events_from_now_on(live):  # noqa: F811
    import httpx
    from test_api_live import read_events

    base, store, _ = live
    a, b = sweep_of_two(store)
    store.claim("w/1")
    store.claim("w/2")
    store.finish(a, "finished", progress=1.0)  # before the stream: history, not streamed

    opened = threading.Event()

    def follow(got, headers=None, count=2):
        url = f"{base}/api/notifications/events"
        with httpx.Client(timeout=60) as c, c.stream("GET", url, headers=headers or {}) as r:

            def enough(events):
                opened.set()
                return len([e for e in events if e[0] == "notice"]) >= count

            got.extend(read_events(r, enough))

    got: list = []
    thread = threading.Thread(target=follow, args=(got,), daemon=True)
    thread.start()
    assert opened.wait(60)  # its first event: where "from now on" starts
    assert got == [] and store.mark_stalled(b, "w/2", utcnow(), 130.0)
    store.finish(b, "failed", error="RuntimeError: boom")
    thread.join(timeout=60)
    # The run's stall and failure, then the sweep's end; not the first run's earlier finish.
    assert got[0][0] == "head" and got[0][2] == {"id": 1} and got[0][1] == "1"
    assert [(e, d["subject"], d["subject_id"], d["event"]) for e, _, d in got[1:]] == [
        ("notice", "run", b, "stalled"), ("notice", "run", b, "failed"),
    ]  # fmt: skip
    assert got[1][2]["path"] == f"/#/run/{b}" and got[1][2]["delivery"] == "off"
    # A reconnect after the first gets the rest, once.
    rest: list = []
    follow(rest, headers={"Last-Event-ID": got[1][1]}, count=2)
    assert [(d["subject"], d["event"]) for _, _, d in rest] == [
        ("run", "failed"),
        ("sweep", "failed"),
    ]
    listed = httpx.get(f"{base}/api/notifications").json()
    assert [(n["subject"], n["event"]) for n in listed] == [
        ("run", "finished"), ("run", "stalled"), ("run", "failed"), ("sweep", "failed"),
    ]  # fmt: skip
    assert listed[0]["text"].startswith(f"Run {a} 'pair")
    assert (
        httpx.get(f"{base}/api/notifications", params={"after": listed[2]["id"]}).json()[0][
            "subject"
        ]
        == "sweep"
    )
    bad = httpx.get(f"{base}/api/notifications/events", headers={"Last-Event-ID": "x"})
    assert bad.status_code == 422
    assert httpx.get(f"{base}/api/notifications", params={"limit": 0}).status_code == 422
