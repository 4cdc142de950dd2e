"""API latency and live-stream delay on a file SQLite database.

    python benchmarks/bench_api.py [--points 1000000] [--runs 1000] [--fanout 100] [--json FILE]

Measures, through uvicorn and httpx on loopback:
- p50/p95 of listing 1,000 runs (``GET /api/runs?limit=1000``),
- p50/p95 of a 2,000-point downsampled series of a 1,000,000-point metric,
- the delay from a point's commit to its arrival at an SSE client (``/api/runs/{id}/events``);
- fan-out (``--fanout N``): real training runs (a worker process, tiny, 4 envs x 16 steps),
  each trial the same run from scratch (same seed: the same work), alternately alone and with
  N clients that each hold its run page and the runs page open (2N streams, from another
  process, opened as the dashboard does, before training starts): the run's frames/s over
  its updates after the first ``--warm-updates`` (by its own clock) and ``GET /api/runs`` p95
  during each trial, for the dashboard's page (50 runs) and the API's largest (1,000). The
  simulator's caches are filled first (``avnav sim prewarm``); each loaded trial is compared
  with its two idle neighbours, and the cost's 95 % interval is over those rounds.
Goals (issues 5 and 16): p95 < 100 ms for both queries, events-to-client < 1 s; N = 100 clients
cost < 5 % of training frames/s and keep ``GET /api/runs`` p95 < 100 ms.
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
from latency import percentiles
from machine import describe


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def timed(client: httpx.Client, url: str, params: dict, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        r = client.get(url, params=params)
        r.raise_for_status()
        out.append(time.perf_counter() - t)
    return out


# Browser tabs on raw sockets: they read and drop the bytes, as little CPU as a client can
# take on the server's machine (a browser parses events on its own machine).
CLIENTS = """
import asyncio, json, sys, urllib.parse
base, run, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
host, port = base.removeprefix("http://").split(":")
KEYS = "train/return,train/success,train/spl,train/sna,loss/policy,loss/value,loss/entropy"
def request(path, params):
    q = urllib.parse.urlencode(params)
    head = f"GET {path}?{q} HTTP/1.1\\r\\nHost: {host}:{port}\\r\\n"
    return (head + "Connection: close\\r\\n\\r\\n").encode()
async def fetch(path, params):
    reader, writer = await asyncio.open_connection(host, int(port))
    writer.write(request(path, params))
    data = await reader.read(-1)
    writer.close()
    return data.split(b"\\r\\n\\r\\n", 1)[1]
open_streams = 0
async def follow(path, params):
    global open_streams
    reader, writer = await asyncio.open_connection(host, int(port))
    writer.write(request(path, params))
    first = True
    while await reader.read(65536):
        if first:  # every tab has loaded its page and its stream answers: say so once
            first, open_streams = False, open_streams + 1
            if open_streams == 2 * n:
                print("ready", flush=True)
    writer.close()
async def run_tab():  # the run page: its series, then the stream from their cursor
    while True:
        m = json.loads(await fetch(f"/api/runs/{run}/metrics", {"keys": KEYS}))
        await follow(f"/api/runs/{run}/events", {"episodes": "eval", "keys": KEYS,
                                                 "after": m["cursor"]})
        await asyncio.sleep(1.0)  # a stream that ended (the run did): reconnect, as a tab does
async def runs_tab():  # the runs page: the list, then its stream
    while True:
        await fetch("/api/runs", {"limit": 100})
        await follow("/api/events", {})
        await asyncio.sleep(1.0)
async def main():
    await asyncio.gather(*(tab() for _ in range(n) for tab in (run_tab, runs_tab)))
asyncio.run(main())
"""


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def fanout(
    base: str,
    store,
    env: dict,
    clients: int,
    rounds: int,
    updates: int,
    warm: int,
    train_nice: int = 0,
) -> dict:
    """Training frames/s and run-list latency with 0 and ``clients`` clients, alternating:
    ``rounds`` loaded trials, each between two idle ones. Every trial trains the same run
    afresh (same config and seed: the same episodes and the same arithmetic) in a new worker,
    so trials differ only in what runs beside them; frames/s is over updates ``warm`` + 1 to
    ``updates`` by the run's own clock (`perf/rollout_seconds` + `perf/update_seconds`). In
    a loaded trial the clients open the run's page and the runs page before training starts."""
    import subprocess
    import sys

    from scipy import stats

    from trainer.presets import preset_config

    # Warm caches: tiny's spectrograms and views on disk before the first trial.
    prewarm = [sys.executable, "-m", "backend", "sim", "prewarm", "--dataset", "tiny",
               "--splits", "train", "--sounds", "heard", "--spectrograms"]  # fmt: skip
    subprocess.run(prewarm, check=True, env={**os.environ, **env}, stdout=subprocess.DEVNULL)

    config = preset_config("tiny-depth-concat-quick", num_envs=4, rollout_steps=16, seed=0,
                           num_updates=updates, eval_interval=0, eval_episodes=1,
                           test_episodes=0, checkpoint_interval=updates)  # fmt: skip
    for queued in store.list_runs(status="queued"):  # the workers are to train these only
        store.request_cancel(queued.id)
    root = Path(__file__).resolve().parents[1]
    trials: list[dict] = []
    for n in [0, clients] * rounds + [0]:  # idle trials around each loaded one
        (run,) = store.create_runs([config])
        followers, connect_s = None, None
        if n:
            # The clients stand for browsers on other machines: niced, so that on this
            # machine they take what training leaves (the server's own cost is measured).
            followers = subprocess.Popen(["nice", "-n", "19", sys.executable, "-c", CLIENTS,
                                          base, str(run), str(n)],
                                         stdout=subprocess.PIPE, text=True)  # fmt: skip
            began = time.perf_counter()
            if followers.stdout.readline().strip() != "ready":
                raise RuntimeError("the fan-out clients stopped before all connected")
            connect_s = time.perf_counter() - began
        # train_nice > 0: training yields the CPU to the server (its child inherits it).
        worker = subprocess.Popen(["nice", "-n", str(train_nice), sys.executable, "-m",
                                   "backend", "worker", "--exit-when-idle"], cwd=root,
                                  env={**os.environ, **env}, stdout=subprocess.DEVNULL)  # fmt: skip
        lists: list[float] = []
        pages: list[float] = []
        t0, cpu0 = time.perf_counter(), time.process_time()
        clients0 = cpu_seconds(followers.pid) if followers else 0.0
        with httpx.Client(base_url=base, timeout=60) as client:
            while worker.poll() is None:
                lists += timed(client, "/api/runs", {"limit": 1000}, 1)
                pages += timed(client, "/api/runs", {"limit": 50}, 1)
                time.sleep(0.5)
        t1, cpu1 = time.perf_counter(), time.process_time()
        clients_cpu = (cpu_seconds(followers.pid) if followers else 0.0) - clients0
        if followers is not None:
            followers.terminate()
            followers.wait()
        if store.get_run(run).status != "finished":
            raise RuntimeError(f"trial run {run} ended {store.get_run(run).status}")
        seconds = sum(v for key in ("perf/rollout_seconds", "perf/update_seconds")
                      for u, _, v in store.series(run, key) if u > warm)  # fmt: skip
        frames = (updates - warm) * config.num_envs * config.rollout_steps
        # The server: this process (uvicorn, the feeds, and the timed list requests).
        trials.append({"clients": n, "run": run, "fps": frames / seconds,
                       "server_cpu_percent": 100 * (cpu1 - cpu0) / (t1 - t0),
                       "clients_cpu_percent": 100 * clients_cpu / (t1 - t0),
                       "connect_s": connect_s, "trial_s": t1 - t0,
                       "list_1000_runs": percentiles(lists),
                       "list_50_runs": percentiles(pages)})  # fmt: skip
        print(json.dumps(trials[-1]), flush=True)
    # Each loaded trial against its two idle neighbours (the machine's speed drifts).
    fps = [p["fps"] for p in trials]
    idle = [(fps[i - 1] + fps[i + 1]) / 2 for i in range(1, len(fps), 2)]
    loaded = fps[1::2]
    costs = [100 * (1 - lo / i) for lo, i in zip(loaded, idle, strict=True)]
    server = [p["server_cpu_percent"] for p in trials]
    low = high = None  # an interval needs two rounds or more
    if len(costs) > 1:
        low, high = map(float, stats.t.interval(0.95, len(costs) - 1, loc=np.mean(costs),
                                                scale=stats.sem(costs)))  # fmt: skip
    return {"clients": clients, "streams": 2 * clients, "updates": updates, "warm": warm,
            "train_nice": train_nice, "trials": trials,
            "fps_idle": float(np.mean(idle)), "fps_with_clients": float(np.mean(loaded)),
            "fps_cost_percent_per_round": costs,
            "fps_cost_percent_mean_ci95": [float(np.mean(costs)), low, high],
            "server_cpu_percent_idle": float(np.mean(server[0::2])),
            "server_cpu_percent_with_clients": float(np.mean(server[1::2]))}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--points", type=int, default=1_000_000)
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--fanout", type=int, default=0, help="clients for the fan-out case")
    parser.add_argument("--rounds", type=int, default=4, help="loaded fan-out trials")
    parser.add_argument("--trial-updates", type=int, default=120,
                        help="updates per fan-out trial (tiny: 64 frames each)")  # fmt: skip
    parser.add_argument("--warm-updates", type=int, default=40,
                        help="a trial's first updates, not timed (start-up)")  # fmt: skip
    parser.add_argument("--train-nice", type=int, default=0,
                        help="the fan-out's worker (and so its training) at this nice")  # fmt: skip
    parser.add_argument("--server-nice", type=int, default=0,
                        help="the server (event loop, request threads) at this nice")  # fmt: skip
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

    def serve():
        # Linux keeps a nice value per thread; the request threads this one starts inherit it.
        os.setpriority(os.PRIO_PROCESS, 0, args.server_nice)
        server.run()

    threading.Thread(target=serve, daemon=True).start()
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
    if args.fanout:
        env = {k: os.environ[k] for k in ("AVNAV_DATABASE_URL", "AVNAV_RUNS")}
        result["server_nice"] = args.server_nice
        result["fanout"] = fanout(base, store, env, args.fanout, args.rounds, args.trial_updates,
                                  args.warm_updates, args.train_nice)  # fmt: skip
    server.should_exit = True
    print(json.dumps(result, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
