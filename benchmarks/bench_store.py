"""Experiment-store throughput on SQLite and PostgreSQL (results in docs/BENCHMARKS.md).

    python benchmarks/bench_store.py [--points N] [--writers 16] [--flush-every 0.5] [--json F]

Measures:
- metric points ingested per second through the DB sink (as a training run writes them: 20
  keys per update, flushed every second or so), the time to read one series of all its points,
  and to read it downsampled to 2,000 points (min/max buckets);
- ``--writers`` processes, each one run, writing a flush of 20 keys x 10 updates every
  ``--flush-every`` seconds (0: as fast as they can) for ``--seconds`` into runs that already
  hold 100,000 points, while this process reads (the run list and a downsampled series) in a
  loop: total points/s, each flush's transaction time, and the readers' latency (writers must
  not starve readers).
Without ``--postgres`` a throwaway PostgreSQL server is started (tests/pg.py) if the binaries
are there.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from latency import percentiles  # noqa: E402
from machine import describe, save  # noqa: E402
from scratch import scratch_folder  # noqa: E402

KEYS = 20


def bench(url: str, points: int) -> dict[str, float]:
    from backend import queries
    from backend.db_sink import DBSink
    from backend.store import Store
    from trainer.presets import preset_config

    store = Store(url)
    (run,) = store.create_runs([preset_config("smoke")])
    sink = DBSink(store, run, flush_seconds=1.0)
    keys = [f"bench/k{i}" for i in range(KEYS)]
    updates = points // KEYS
    t = time.perf_counter()
    for u in range(1, updates + 1):
        sink.log_scalars(u, 750 * u, {k: float(u % 97) for k in keys})
    sink.close()
    ingest = updates * KEYS / (time.perf_counter() - t)
    # One long series of ``points`` points for the read timings.
    store.add_points(run, [(u, 10 * u, "bench/long", float(u % 1000)) for u in range(points)])
    t = time.perf_counter()
    full = store.series(run, "bench/long")
    read_full = time.perf_counter() - t
    t = time.perf_counter()
    down = queries.series(store, run, "bench/long", max_points=2000)
    read_down = time.perf_counter() - t
    assert len(full) == points and len(down["x"]) <= 1000 and down["count"] == points
    return {"ingest_points_per_s": ingest, "read_full_s": read_full, "read_2000_s": read_down}


def writer(url: str, run: int, seconds: float, every: float, start, out) -> None:
    """One training run's sink: a flush every ``every`` seconds (0: as fast as it can)."""
    from backend.store import Store

    store = Store(url)
    update, times = 5000, []  # past the 100,000 points already there
    start.wait()
    stop = time.perf_counter() + seconds
    while time.perf_counter() < stop:
        rows = [(u, 750 * u, f"bench/k{i}", float(u % 97))
                for u in range(update, update + 10) for i in range(KEYS)]  # fmt: skip
        t = time.perf_counter()
        store.add_points(run, rows)
        times.append(time.perf_counter() - t)
        update += 10
        time.sleep(max(0.0, every - times[-1]))
    out.put(times)


def concurrent(url: str, writers: int, seconds: float, every: float) -> dict:
    from backend import queries
    from backend.store import Store
    from trainer.presets import preset_config

    store = Store(url)
    runs = store.create_runs([preset_config("smoke", seed=i) for i in range(writers)])
    for run in runs:  # each run already 5,000 updates long: flushes land in full buckets
        store.add_points(run, [(u, 750 * u, f"bench/k{i}", float(u % 97))
                               for u in range(5000) for i in range(KEYS)])  # fmt: skip
    ctx = multiprocessing.get_context("spawn")
    start, out = ctx.Event(), ctx.Queue()
    procs = [ctx.Process(target=writer, args=(url, r, seconds, every, start, out)) for r in runs]
    for p in procs:
        p.start()
    time.sleep(3.0)  # the writers import and connect
    start.set()
    t0 = time.perf_counter()
    reads: list[float] = []
    while time.perf_counter() - t0 < seconds:
        t = time.perf_counter()
        store.list_runs(limit=1000)
        queries.series(store, runs[0], "bench/k0", max_points=2000)
        reads.append(time.perf_counter() - t)
        time.sleep(0.05)
    flushes = [out.get(timeout=120) for _ in procs]
    for p in procs:
        p.join()
    txn = [t for f in flushes for t in f]
    return {
        "writers": writers,
        "flush_every_s": every,
        "points_per_s": len(txn) * 10 * KEYS / seconds,
        "flush_200_points": percentiles(txn),
        "read_list_and_series": percentiles(reads),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--points", type=int, default=1_000_000)
    parser.add_argument("--writers", type=int, default=16, help="concurrent writer runs")
    parser.add_argument("--seconds", type=float, default=20.0, help="length of that case")
    parser.add_argument("--flush-every", type=float, default=0.5, help="seconds between flushes")
    parser.add_argument("--postgres", help="a PostgreSQL URL (default: start a throwaway server)")
    parser.add_argument("--json", help="also write the results here")
    args = parser.parse_args()
    folder = scratch_folder("avnav-bench-store-")

    def run_all(url: str, name: str) -> dict:
        out = bench(url, args.points)
        if args.writers:
            out["concurrent"] = concurrent(url, args.writers, args.seconds, args.flush_every)
        print(f"{name}: {json.dumps(out)}", flush=True)
        return out

    results = {"sqlite": run_all(f"sqlite:///{folder / 'bench.db'}", "sqlite")}
    server = None
    url = args.postgres
    if url is None:
        try:
            from pg import PostgresServer

            server = PostgresServer()
            url = server.start()
        except Exception as exc:  # no server available: report SQLite only
            print(f"postgres skipped: {exc}")
    if url:
        pg_url = url
        if server is not None:
            pg_url = server.create_database("bench")
        results["postgres"] = run_all(pg_url, "postgres")
    if server is not None:
        server.stop()
    for db, r in results.items():
        print(
            f"{db:>8}: ingest {r['ingest_points_per_s']:,.0f} points/s, read {args.points:,}"
            f" points {r['read_full_s']:.2f} s, 2,000 downsampled {1000 * r['read_2000_s']:.0f} ms"
        )
        if "concurrent" in r:
            c = r["concurrent"]
            print(
                f"{'':>8}  {c['writers']} writers (a flush every {c['flush_every_s']} s):"
                f" {c['points_per_s']:,.0f} points/s, flush"
                f" p50/p95 {c['flush_200_points']['p50_ms']:.1f}/"
                f"{c['flush_200_points']['p95_ms']:.1f} ms, reads p50/p95"
                f" {c['read_list_and_series']['p50_ms']:.1f}/"
                f"{c['read_list_and_series']['p95_ms']:.1f} ms"
            )
    save({**results, "machine": describe()}, args.json)


if __name__ == "__main__":
    main()
