"""API latency and live-stream delay on a file SQLite database.

    python benchmarks/bench_api.py [--points 1000000] [--runs 1000] [--fanout 100] [--json FILE]

Measures, through uvicorn and httpx on loopback:
- p50/p95 of listing 1,000 runs (``GET /api/runs?limit=1000``),
- p50/p95 of a 2,000-point downsampled series of a 1,000,000-point metric,
- the delay from a point's commit to its arrival at an SSE client (``/api/runs/{id}/events``);
- fan-out (``--fanout N``): a real training run (a worker process; ``--train-preset``, by
  default tiny in a 4 envs x 16 steps shape whose updates come several times a second, the
  harshest case for the streams; a study's preset on replica-like logs an update every few
  seconds, as researchers' runs do) while N clients, which loaded its run page and the runs
  page once (from another process, as the dashboard does), keep their 2N streams open in
  every other window of ``--window-seconds``: the run's frames/s in each window (by its own
  clock) and ``GET /api/runs`` p95, for the dashboard's page (50 runs) and the API's largest
  (1,000). The simulator's caches are filled first (``avnav sim prewarm``: views, and for
  tiny every train spectrogram; a larger dataset's spectrograms fill as the run trains);
  each window with streams is compared with its two neighbours without, and the cost's 95 %
  interval is over them.
  The clients stand for browsers on other machines: ``--clients nice`` runs them at nice 19,
  ``--clients idle`` under SCHED_IDLE (they then never preempt training).
Goals (issues 5 and 16): p95 < 100 ms for both queries, events-to-client < 1 s; N = 100 clients
cost < 5 % of training frames/s and keep ``GET /api/runs`` p95 < 100 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import threading
import time
from pathlib import Path

import httpx
import numpy as np
from latency import percentiles
from machine import describe, report
from scratch import scratch_api_env

TINY_PRESET = "tiny-depth-concat-quick"


def _sched_idle() -> None:
    os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))


# How the fan-out's clients are scheduled (``--clients``): set in the client process before it runs.
CLIENT_POLICIES = {"nice": lambda: os.nice(19), "idle": _sched_idle}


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
# take on the server's machine (a browser parses events on its own machine). Each tab loads
# its page once, then opens or closes its stream on the commands "open" / "close" (stdin),
# reconnecting from the last event id it saw (Last-Event-ID), as a browser's EventSource does.
CLIENTS = """
import asyncio, json, sys, urllib.parse
base, run, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
host, port = base.removeprefix("http://").split(":")
KEYS = "train/return,train/success,train/spl,train/sna,loss/policy,loss/value,loss/entropy"
def request(path, params, last=None):
    q = urllib.parse.urlencode(params)
    head = f"GET {path}?{q} HTTP/1.1\\r\\nHost: {host}:{port}\\r\\n"
    if last:
        head += f"Last-Event-ID: {last}\\r\\n"
    return (head + "Connection: close\\r\\n\\r\\n").encode()
async def fetch(path, params):
    reader, writer = await asyncio.open_connection(host, int(port))
    writer.write(request(path, params))
    data = await reader.read(-1)
    writer.close()
    return data.split(b"\\r\\n\\r\\n", 1)[1]
class Tab:
    def __init__(self, path, params):
        self.path, self.params, self.last = path, params, None
    async def follow(self, answered):
        reader, writer = await asyncio.open_connection(host, int(port))
        writer.write(request(self.path, self.params, self.last))
        tail, first = b"", True
        try:
            while data := await reader.read(65536):
                if first:
                    first = False
                    answered()
                tail = (tail + data)[-8192:]
                i = tail.rfind(b"\\nid: ")
                j = tail.find(b"\\n", i + 5) if i >= 0 else -1
                if j > 0:
                    self.last = tail[i + 5 : j].decode()
        finally:
            writer.close()
async def main():
    tabs = []
    for _ in range(n):  # the run page: its series, then its stream from their cursor
        m = json.loads(await fetch(f"/api/runs/{run}/metrics", {"keys": KEYS}))
        tabs.append(Tab(f"/api/runs/{run}/events",
                        {"episodes": "eval", "keys": KEYS, "after": m["cursor"]}))
    for _ in range(n):  # the runs page: the list, then its stream
        await fetch("/api/runs", {"limit": 100})
        tabs.append(Tab("/api/events", {}))
    loop = asyncio.get_running_loop()
    commands = asyncio.StreamReader()
    await loop.connect_read_pipe(lambda: asyncio.StreamReaderProtocol(commands), sys.stdin)
    print("loaded", flush=True)
    tasks = []
    while command := (await commands.readline()).decode().strip():
        if command == "open":
            done, count = asyncio.Event(), [0]
            def answered():
                count[0] += 1
                if count[0] == len(tabs):
                    done.set()
            tasks = [asyncio.create_task(t.follow(answered)) for t in tabs]
            await done.wait()
        else:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
        print(command, flush=True)
asyncio.run(main())
"""


LIST_EVERY = 4  # fan-out: the 1,000-run list is timed every 4th second of a window


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a process so far (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def feed_versions(feeds) -> dict[str, int]:
    """Wake-ups so far of the server's run feed ("run") and run list feed ("list")."""
    if feeds is None:
        return {}
    return {"list" if source == "list" else "run": v for source, v in feeds.wake_ups().items()}


def fanout(
    base: str,
    store,
    env: dict,
    clients: int,
    rounds: int,
    window: float,
    warmup: int,
    train_nice: int = 0,
    settle: float = 5.0,
    feeds=None,
    clients_policy: str = "nice",
    train_preset: str = TINY_PRESET,
) -> dict:
    """Training frames/s and run-list latency in windows of ``window`` s, alternately with
    no stream open and with ``clients`` dashboards' 200 streams open, ``rounds`` open windows
    each between two closed ones, on one training run after ``warmup`` frames.

    The machine's own speed drifts by up to 30 % over minutes (the same run trained from
    scratch ran at 61-118 frames/s): windows seconds apart cancel that drift where minutes
    apart did not. The clients load their pages once and then only open and close their
    streams; a window starts ``settle`` s after every stream has answered (opening: the
    burst of catching up is measured apart) or once the feeds have stopped
    (``feeds.IDLE_SECONDS`` after the last stream closed). frames/s of a window is by the
    run's own clock: the updates that started and ended in it, their frames over their
    ``perf/rollout_seconds`` + ``perf/update_seconds``. With the server's ``feeds``, a window
    also counts the wake-ups of its run's and its run list's streams (each writes to all of
    them: the server's work grows with them)."""
    import subprocess
    import sys

    from scipy import stats

    from backend.api.feeds import IDLE_SECONDS
    from trainer.presets import preset_config

    shape = {"num_envs": 4, "rollout_steps": 16} if train_preset == TINY_PRESET else {}
    config = preset_config(train_preset, num_updates=100_000, eval_interval=0,
                           checkpoint_interval=1000, **shape)  # fmt: skip
    # Warm caches on disk before the run starts: the views, and tiny's spectrograms (all of
    # replica-like's train spectrograms are ~31 GiB: those fill as the run trains, a drift
    # that a window's two neighbours cancel).
    prewarm = [sys.executable, "-m", "backend", "sim", "prewarm", "--dataset", config.dataset,
               "--splits", "train", "--sounds", config.sounds]  # fmt: skip
    if config.dataset == "tiny":
        prewarm.append("--spectrograms")
    subprocess.run(prewarm, check=True, env={**os.environ, **env}, stdout=subprocess.DEVNULL)
    for queued in store.list_runs(status="queued"):  # the worker is to train this one only
        store.request_cancel(queued.id)
    (run,) = store.create_runs([config])
    root = Path(__file__).resolve().parents[1]
    # train_nice > 0: training yields the CPU to the server (its children inherit the nice).
    worker = subprocess.Popen(["nice", "-n", str(train_nice), sys.executable, "-m", "backend",
                               "worker"], cwd=root,
                              env={**os.environ, **env}, stdout=subprocess.DEVNULL)  # fmt: skip
    # The clients stand for browsers on other machines: so that on this machine they take
    # only what training leaves (the server's own cost is measured), they run at nice 19 or,
    # closer still, under SCHED_IDLE, whose wake-ups never preempt a normal task (a nice-19
    # task's may: each of training's two threads it preempts stalls the other).
    followers = subprocess.Popen([sys.executable, "-c", CLIENTS, base, str(run), str(clients)],
                                 preexec_fn=CLIENT_POLICIES[clients_policy],
                                 stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                 text=True)  # fmt: skip

    def tell(command: str) -> float:
        began = time.perf_counter()
        followers.stdin.write(command + "\n")
        followers.stdin.flush()
        if followers.stdout.readline().strip() != command:
            raise RuntimeError(f"the fan-out clients stopped ({command})")
        return time.perf_counter() - began

    # When each update ended (the run's row after it), polled: a window's updates.
    ends: dict[int, float] = {}
    watching = threading.Event()

    def watch() -> None:
        while not watching.is_set():
            r = store.get_run(run)
            if r is not None and r.update and r.update not in ends:
                ends[r.update] = time.perf_counter()
            time.sleep(0.1)  # updates take 0.3-5 s: this places them; their length is the run's own

    windows: list[dict] = []
    try:
        if followers.stdout.readline().strip() != "loaded":
            raise RuntimeError("the fan-out clients stopped before their pages loaded")
        while (store.get_run(run).env_steps or 0) < warmup:  # started, caches warming
            time.sleep(1.0)
        threading.Thread(target=watch, daemon=True).start()
        time.sleep(IDLE_SECONDS + 1)  # the feeds the page loads started have stopped
        for opened in [False, True] * rounds + [False]:
            switch_s = 0.0  # the first window: closed already
            settle_cpu = None
            if opened:
                switch_s = tell("open")
                # Opening is a burst, not the steady state: every runs page gets all 1,000
                # runs' rows, every run page the points since its last event; the writes go
                # on after each stream's first bytes, as fast as the niced clients drain
                # them. Measured apart, so that the window holds open dashboards only.
                s0, c0 = time.perf_counter(), time.process_time()
                time.sleep(settle)
                settle_cpu = 100 * (time.process_time() - c0) / (time.perf_counter() - s0)
            elif windows:
                switch_s = tell("close")
                time.sleep(IDLE_SECONDS + 1)  # the feeds stop
            lists: list[float] = []
            pages: list[float] = []
            t0, cpu0 = time.perf_counter(), time.process_time()
            clients0 = cpu_seconds(followers.pid)
            wakes0 = feed_versions(feeds)
            with httpx.Client(base_url=base, timeout=60) as client:
                # Sampled, not hammered: a 1,000-run list is ~0.1 s of CPU, and at two a
                # second the timing alone took a fifth of a core from training in every
                # window, more than the streams it is there to judge.
                tick = 0
                while time.perf_counter() - t0 < window:
                    pages += timed(client, "/api/runs", {"limit": 50}, 1)
                    if tick % LIST_EVERY == 0:
                        lists += timed(client, "/api/runs", {"limit": 1000}, 1)
                    tick += 1
                    time.sleep(1.0)
            t1, cpu1 = time.perf_counter(), time.process_time()
            clients_cpu = cpu_seconds(followers.pid) - clients0
            wakes = {k: (v - wakes0.get(k, 0)) / (t1 - t0) for k, v in feed_versions(feeds).items()}
            windows.append({"streams": 2 * clients if opened else 0, "t0": t0, "t1": t1,
                            "switch_s": switch_s, "settle_server_cpu_percent": settle_cpu,
                            "server_cpu_percent": 100 * (cpu1 - cpu0) / (t1 - t0),
                            "clients_cpu_percent": 100 * clients_cpu / (t1 - t0),
                            "wakes_per_s": wakes,
                            "list_1000_runs": percentiles(lists),
                            "list_50_runs": percentiles(pages)})  # fmt: skip
        time.sleep(2.0)  # the last window's last update is logged
    finally:
        watching.set()
        followers.terminate()
        followers.wait()
        store.request_cancel(run)
        worker.terminate()
        worker.wait(timeout=60)
    seconds = {
        u: r + p
        for (u, _, r), (_, _, p) in zip(
            store.series(run, "perf/rollout_seconds"),
            store.series(run, "perf/update_seconds"),
            strict=True,
        )
    }
    frames_per_update = config.num_envs * config.rollout_steps
    for w in windows:  # an update ran inside a window if it and the one before ended in it
        inside = [u for u, t in ends.items() if u - 1 in ends and w["t0"] <= ends[u - 1]
                  and t <= w["t1"] and u in seconds]  # fmt: skip
        if not inside:
            seen = sum(w["t0"] <= t <= w["t1"] for t in ends.values())
            raise RuntimeError(f"no whole update fell in a {window} s window ({seen} ended in "
                               "it): make --window-seconds longer")  # fmt: skip
        w["updates"] = len(inside)
        w["fps"] = frames_per_update * len(inside) / sum(seconds[u] for u in inside)
        print(json.dumps(w), flush=True)
    fps = [w["fps"] for w in windows]
    idle = [(fps[i - 1] + fps[i + 1]) / 2 for i in range(1, len(fps), 2)]
    loaded = fps[1::2]
    costs = [100 * (1 - lo / i) for lo, i in zip(loaded, idle, strict=True)]
    server = [w["server_cpu_percent"] for w in windows]
    low = high = None  # an interval needs two rounds or more
    if len(costs) > 1:
        low, high = map(float, stats.t.interval(0.95, len(costs) - 1, loc=np.mean(costs),
                                                scale=stats.sem(costs)))  # fmt: skip
    return {"clients": clients, "streams": 2 * clients, "window_s": window,
            "train_nice": train_nice, "clients_policy": clients_policy,
            "train_preset": train_preset, "num_envs": config.num_envs,
            "rollout_steps": config.rollout_steps, "windows": windows,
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
    parser.add_argument("--rounds", type=int, default=20, help="fan-out windows with streams")
    parser.add_argument("--window-seconds", type=float, default=10.0)
    parser.add_argument("--settle-seconds", type=float, default=5.0,
                        help="after the streams opened, before their window starts")  # fmt: skip
    parser.add_argument("--warmup-frames", type=int, default=5_000,
                        help="frames the fan-out's run trains before the first window")  # fmt: skip
    parser.add_argument("--train-nice", type=int, default=0,
                        help="the fan-out's worker (and so its training) at this nice")  # fmt: skip
    parser.add_argument("--server-nice", type=int, default=0,
                        help="the server (event loop, request threads) at this nice")  # fmt: skip
    parser.add_argument("--clients", choices=sorted(CLIENT_POLICIES), default="nice",
                        help="the fan-out's clients at nice 19 or under SCHED_IDLE")  # fmt: skip
    parser.add_argument("--train-preset", default=TINY_PRESET,
                        help="the fan-out's training run (tiny: 4 envs x 16 steps)")  # fmt: skip
    parser.add_argument("--json")
    args = parser.parse_args()
    from trainer.presets import PRESETS

    if args.train_preset not in PRESETS:
        parser.error(f"--train-preset {args.train_preset!r} is not one of {sorted(PRESETS)}")
    scratch_api_env("avnav-bench-api-")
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
        if args.server_nice:  # Linux keeps a nice value per thread; the request threads
            os.setpriority(os.PRIO_PROCESS, 0, args.server_nice)  # this one starts inherit it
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
        result["fanout"] = fanout(base, store, env, args.fanout, args.rounds, args.window_seconds,
                                  args.warmup_frames, args.train_nice,
                                  args.settle_seconds, app.state.feeds,
                                  args.clients, args.train_preset)  # fmt: skip
    server.should_exit = True
    report(result, args.json)


if __name__ == "__main__":
    main()
