"""What the ``avnav`` client costs a training script, and how fast it delivers (docs/BENCHMARKS.md).

    python benchmarks/bench_client.py [--calls 200000] [--points 1000000] [--json F]

Measures:
- ``run.log()`` of 10 keys, per call (p50 / p99 / p99.9 in microseconds), timed around each call
  in the script's own thread while the client's background thread spools and sends, against a
  server that is ``up`` (``avnav serve`` on SQLite), ``slow`` (accepts connections and never
  answers: every send waits for its 15 s timeout) and ``down`` (nothing listens: refused);
- points per second delivered to the local server: ``--points`` logged as fast as the script
  can, until ``finish()`` returns with the store holding every one (counted in the database).
Goals (issue 40): p99 < 50 us per log() of 10 keys; >= 50,000 points/s delivered.
"""

from __future__ import annotations

import argparse
import os
import socket
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import numpy as np  # noqa: E402
from machine import describe, report  # noqa: E402

KEYS = [f"bench/key_{i}" for i in range(10)]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def serve(db: Path) -> tuple[subprocess.Popen, str]:
    port = free_port()
    env = {**os.environ, "AVNAV_DATABASE_URL": f"sqlite:///{db}", "AVNAV_VIEWER_PORT": "off",
           "AVNAV_RUNS": str(db.parent / "runs")}  # fmt: skip
    env.pop("AVNAV_TOKEN", None)
    proc = subprocess.Popen([sys.executable, "-m", "backend", "serve", "--port", str(port)],
                            cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.STDOUT)  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    import urllib.request

    deadline = time.time() + 120
    while True:
        try:
            urllib.request.urlopen(url + "/api/health", timeout=2).read()
            return proc, url
        except OSError:
            if time.time() > deadline:
                raise RuntimeError("avnav serve did not start") from None
            time.sleep(0.2)


def silent_server() -> tuple[socket.socket, str]:
    """A server that accepts connections and never answers (a hung or overloaded one)."""
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(128)
    held = []

    def accept():
        while True:
            try:
                held.append(sock.accept()[0])
            except OSError:
                return

    threading.Thread(target=accept, daemon=True).start()
    return sock, f"http://127.0.0.1:{sock.getsockname()[1]}"


def log_cost(url: str, calls: int, spool: Path, wait: float) -> dict:
    import avnav

    run = avnav.init(name="bench log()", url=url, spool=spool)
    values = dict.fromkeys(KEYS, 0.5)
    timings = np.empty(calls, dtype=np.int64)
    clock = time.perf_counter_ns
    for step in range(calls):
        t = clock()
        run.log(values, step=step)
        timings[step] = clock() - t
        if step % 1000 == 999:
            time.sleep(0.001)  # a training step does work between logs: the sender runs then
    run.finish(timeout=wait)  # a server that is not up: what is left stays in the spool
    us = timings / 1000.0
    return {
        "calls": calls,
        "p50_us": round(float(np.percentile(us, 50)), 2),
        "p99_us": round(float(np.percentile(us, 99)), 2),
        "p99_9_us": round(float(np.percentile(us, 99.9)), 2),
        "max_us": round(float(us.max()), 1),
    }


def delivery(url: str, db: Path, points: int, spool: Path) -> dict:
    import avnav

    run = avnav.init(name="bench delivery", url=url, spool=spool)
    steps = points // len(KEYS)
    t0 = time.perf_counter()
    for step in range(steps):
        run.log({k: step * 0.001 for k in KEYS}, step=step)
    logged = time.perf_counter() - t0
    run.finish(timeout=600)
    total = time.perf_counter() - t0
    with sqlite3.connect(db) as c:
        stored = c.execute("select count(*) from metric_points where run_id = ?",
                           (run.id,)).fetchone()[0]  # fmt: skip
    return {
        "points": steps * len(KEYS),
        "stored": stored,
        "log_seconds": round(logged, 2),
        "delivered_seconds": round(total, 2),
        "points_per_s": round(stored / total),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--calls", type=int, default=100_000, help="log() calls timed per server state")
    p.add_argument("--points", type=int, default=1_000_000, help="points delivered")
    p.add_argument("--json", help="also write the result here")
    args = p.parse_args()
    result = {"machine": describe(), "log": {}}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        proc, url = serve(tmp / "experiments.db")
        silent, slow_url = silent_server()
        try:
            down = f"http://127.0.0.1:{free_port()}"
            for state, where in (("up", url), ("slow", slow_url), ("down", down)):
                wait = 600 if state == "up" else 2
                result["log"][state] = log_cost(where, args.calls, tmp / f"spool-{state}", wait)
                print(state, result["log"][state], file=sys.stderr)
            result["delivery"] = delivery(url, tmp / "experiments.db", args.points, tmp / "spool")
        finally:
            silent.close()
            proc.terminate()
            proc.wait(30)
    report(result, args.json)


if __name__ == "__main__":
    main()
