"""Does a notification service that is down or slow slow training? (docs/BENCHMARKS.md)

    python benchmarks/bench_notify.py [--reps 3] [--updates 150] [--json FILE]

Three arms, alternated (none, dead, slow, none, dead, slow, ...), each a fresh database and one
``avnav worker --exit-when-idle`` training one run (the ``smoke`` preset, ``--updates``
updates): ``none`` has no AVNAV_NOTIFY (no notifier thread); ``dead`` points it at a port
nothing listens on (every send is refused at once and retried); ``slow`` at a local server that
answers after 30 s (every send waits out its 5 s timeout). While the run trains, this script
records a finished event every 0.25 s (rows of the notifications table, as other runs ending
would), so the worker's notifier is busy the whole time. Training's frames/s is the median of
the run's ``perf/fps`` points (updates after the 5th), as its own process measured them.
Pause other work on the machine while it runs (the lab's: ``/work/study/pause stop``).
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from datetime import timedelta
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from machine import describe, report

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sqlalchemy import select  # noqa: E402

from backend import notices  # noqa: E402
from backend.models import Notification, Run, utcnow  # noqa: E402
from backend.store import Store  # noqa: E402

EVENT_EVERY_S = 0.25
WARMUP_UPDATES = 5


def slow_server(delay_s: float = 30.0) -> ThreadingHTTPServer:
    class Handler(BaseHTTPRequestHandler):
        def do_POST(self):
            time.sleep(delay_s)
            self.send_response(200)
            self.end_headers()

        def log_message(self, *args):
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


def dead_url() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"http://127.0.0.1:{s.getsockname()[1]}/hook"


def events_while(store: Store, stop: threading.Event) -> int:
    """Record a finished event of the training run every EVENT_EVERY_S until ``stop``."""
    n = 0
    while not stop.wait(EVENT_EVERY_S):
        with store.write() as s:
            run = s.get(Run, 1)
            at = utcnow() + timedelta(milliseconds=n)  # a new occurrence each time
            notices._insert(s, "run", 1, "finished", at, notices.run_message(run, "finished", at))
        n += 1
    return n


def one(arm: str, url: str | None, updates: int, threads: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        env = {
            **os.environ,
            "PYTHONPATH": str(ROOT),
            "AVNAV_DATABASE_URL": f"sqlite:///{tmp}/experiments.db",
            "AVNAV_RUNS": f"{tmp}/runs",
            "AVNAV_TORCH_THREADS": threads,
        }
        env.pop("AVNAV_NOTIFY", None)
        if url:
            env["AVNAV_NOTIFY"] = url
        sets = ["--set", f"num_updates={updates}", "--set", f"checkpoint_interval={updates}"]
        subprocess.run([sys.executable, "-m", "backend", "submit", "--preset", "smoke", *sets],
                       cwd=ROOT, env=env, check=True, capture_output=True)  # fmt: skip
        store = Store(env["AVNAV_DATABASE_URL"])
        with open(f"{tmp}/worker.log", "w") as log:
            worker = subprocess.Popen(
                [sys.executable, "-m", "backend", "worker", "--exit-when-idle"],
                cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT,
            )  # fmt: skip
            stop = threading.Event()
            counted: list[int] = []
            feeder = threading.Thread(target=lambda: counted.append(events_while(store, stop)))
            feeder.start()
            worker.wait(timeout=1800)
            stop.set()
            feeder.join()
        run = store.get_run(1)
        fps = [v for u, _, v in store.series(1, "perf/fps") if u > WARMUP_UPDATES]
        with store.read() as s:
            rows = s.scalars(select(Notification)).all()
        undelivered = sum(r.given_up_at is not None for r in rows)
        store.engine.dispose()
        return {
            "arm": arm,
            "status": run.status,
            "fps_median": statistics.median(fps),
            "updates_measured": len(fps),
            "events": counted[0],
            "given_up": undelivered,
            "tries": sum(r.tries for r in rows),
        }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--updates", type=int, default=150)
    p.add_argument("--threads", default="2", help="AVNAV_TORCH_THREADS of the run")
    p.add_argument("--json")
    args = p.parse_args()
    slow = slow_server()
    urls = {"none": None, "dead": dead_url(), "slow": f"http://127.0.0.1:{slow.server_port}/hook"}
    rows = []
    for rep in range(args.reps):
        for arm, url in urls.items():
            row = one(arm, url, args.updates, args.threads) | {"rep": rep}
            print(row, flush=True)
            rows.append(row)
    summary = {}
    for arm in urls:
        fps = [r["fps_median"] for r in rows if r["arm"] == arm]
        summary[arm] = {"fps_median_of_reps": statistics.median(fps), "fps_reps": fps}
    base = summary["none"]["fps_median_of_reps"]
    for arm in urls:
        summary[arm]["vs_none_percent"] = 100 * (summary[arm]["fps_median_of_reps"] / base - 1)
    report({"machine": describe(), "updates": args.updates, "rows": rows, "summary": summary},
           args.json)  # fmt: skip


if __name__ == "__main__":
    main()
