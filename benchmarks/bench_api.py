"""API latency and live-stream delay on a file SQLite database.

    python benchmarks/bench_api.py [--points 1000000] [--runs 1000] [--json FILE]

Measures, through uvicorn and httpx on loopback:
- p50/p95 of listing 1,000 runs (``GET /api/runs?limit=1000``),
- p50/p95 of a 2,000-point downsampled series of a 1,000,000-point metric,
- the delay from a point's commit to its arrival at an SSE client (``/api/runs/{id}/events``).
Goals (issue 5): p95 < 100 ms for both queries, events-to-client < 1 s.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np
from machine import describe


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def percentiles(samples: list[float]) -> dict[str, float]:
    ms = np.array(samples) * 1000
    return {"p50_ms": float(np.percentile(ms, 50)), "p95_ms": float(np.percentile(ms, 95)),
            "n": len(samples)}  # fmt: skip


def timed(client: httpx.Client, url: str, params: dict, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        r = client.get(url, params=params)
        r.raise_for_status()
        out.append(time.perf_counter() - t)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--points", type=int, default=1_000_000)
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--json")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="avnav-bench-api-"))
    os.environ.update(
        AVNAV_DATABASE_URL=f"sqlite:///{folder / 'experiments.db'}",
        AVNAV_RUNS=str(folder / "runs"),
        AVNAV_VIEWER_PORT="off",
    )
    import uvicorn

    from backend.api.app import create_app
    from backend.settings import load_settings
    from trainer.presets import preset_config

    app = create_app(load_settings())
    store = app.state.store
    t = time.perf_counter()
    ids = store.create_runs([preset_config("smoke", seed=i) for i in range(args.runs)])
    big, live = ids[0], ids[1]
    rng = np.random.default_rng(0)
    values = rng.normal(size=args.points).cumsum()
    for lo in range(0, args.points, 100_000):
        rows = [(u + 1, 16 * (u + 1), "train/return", float(values[u]))
                for u in range(lo, min(lo + 100_000, args.points))]  # fmt: skip
        store.add_points(big, rows)
    setup_s = time.perf_counter() - t
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    threading.Thread(target=server.run, daemon=True).start()
    while not server.started:
        time.sleep(0.05)
    base = f"http://127.0.0.1:{port}"
    result: dict = {"machine": describe(), "runs": args.runs, "points": args.points,
                    "setup_s": setup_s}  # fmt: skip
    with httpx.Client(base_url=base, timeout=60) as client:
        timed(client, "/api/runs", {"limit": 1000}, 3)  # warm up
        result["list_1000_runs"] = percentiles(
            timed(client, "/api/runs", {"limit": 1000}, args.repeats)
        )
        params = {"keys": "train/return", "max_points": 2000}
        got = client.get(f"/api/runs/{big}/metrics", params=params).json()["series"][0]
        assert got["downsampled"] and got["count"] == args.points
        result["series_2000_of_1m"] = percentiles(
            timed(client, f"/api/runs/{big}/metrics", params, args.repeats)
        )
    # Live delay: commit a point, time until the SSE client sees it.
    received: dict[int, float] = {}

    def listen():
        with httpx.Client(timeout=120) as c, c.stream("GET", f"{base}/api/runs/{live}/events") as r:
            for line in r.iter_lines():
                if line.startswith("data:") and '"key"' in line:
                    now = time.perf_counter()
                    for p in json.loads(line[5:]):
                        received.setdefault(p["update"], now)
                    if len(received) >= 40:
                        return

    listener = threading.Thread(target=listen, daemon=True)
    listener.start()
    time.sleep(1.0)
    sent = {}
    for u in range(1, 41):
        sent[u] = time.perf_counter()
        store.add_points(live, [(u, 16 * u, "fusion/beta_v", 0.2)])
        time.sleep(0.3)
    listener.join(timeout=30)
    delays = [received[u] - sent[u] for u in sent if u in received]
    result["events_to_client"] = percentiles(delays) | {"lost": 40 - len(delays)}
    server.should_exit = True
    print(json.dumps(result, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
