"""Experiment-store throughput on SQLite and PostgreSQL (results in docs/BENCHMARKS.md).

    python benchmarks/bench_store.py [--points 1000000] [--postgres URL]

Measures: metric points ingested per second through the DB sink (as a training run writes
them: 20 keys per update, flushed every second or so), the time to read one series of all its
points, and to read it downsampled to 2,000 points (min/max buckets). Without ``--postgres`` a
throwaway PostgreSQL server is started (tests/pg.py) if the binaries are there.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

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


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--points", type=int, default=1_000_000)
    parser.add_argument("--postgres", help="a PostgreSQL URL (default: start a throwaway server)")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="avnav-bench-store-"))
    results = {"sqlite": bench(f"sqlite:///{folder / 'bench.db'}", args.points)}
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
        results["postgres"] = bench(url, args.points)
    if server is not None:
        server.stop()
    for db, r in results.items():
        print(
            f"{db:>8}: ingest {r['ingest_points_per_s']:,.0f} points/s, read {args.points:,}"
            f" points {r['read_full_s']:.2f} s, 2,000 downsampled {1000 * r['read_2000_s']:.0f} ms"
        )


if __name__ == "__main__":
    main()
