"""How right the queue's forecast was: each finished run's duration against what the forecast
(backend/forecast.py) would have said when it was claimed, from the runs finished before it.

    python benchmarks/bench_forecast.py --db sqlite:////path/experiments.db [--imported]
        [--json OUT]
    python benchmarks/bench_forecast.py --cost 5000      # what one forecast costs

Every finished run is taken in the order it started (what it took: the seconds its attempts
trained); its expected duration is ``Durations.expected`` over the runs that had finished by
then (as the queue saw them), next to what it really took. ``--imported`` also counts runs
imported from bundles that trained in one attempt, by their start to end (bundles keep both;
the queue leaves them out, since the machine that trained them may not be this one).
"""

from __future__ import annotations

import argparse
import math
import statistics
from datetime import datetime

from machine import describe, save


def imported_durations(store) -> list[tuple[dict, float, datetime]]:
    """(config, seconds, finished at) of the runs imported from bundles that trained in one
    attempt: their start to end, as the bundles keep both (they carry no trained seconds)."""
    from sqlalchemy import select

    from backend.models import Run

    with store.read() as s:
        rows = s.execute(
            select(Run.config, Run.started_at, Run.finished_at).where(
                Run.status == "finished", Run.run_dir.is_(None), Run.attempts == 1,
                Run.started_at.is_not(None), Run.finished_at > Run.started_at,
            )
        ).all()  # fmt: skip
    return [(config, (end - start).total_seconds(), end) for config, start, end in rows]


def replay(store, imported: bool = False) -> list[dict]:
    """One row per timed run: what the forecast expected of it, what it took."""
    from backend.forecast import Durations, durations

    runs = durations(store, latest=None) + (imported_durations(store) if imported else [])
    runs.sort(key=lambda r: r[2])  # oldest first, as the queue reads them
    rows = []
    for config, seconds, end in sorted(runs, key=lambda r: r[2].timestamp() - r[1]):
        start = end.timestamp() - seconds
        before = [(c, s) for c, s, e in runs if e.timestamp() <= start]
        expected = Durations(before).expected(config)
        rows.append({
            "fusion": config.get("fusion"), "sounds": config.get("sounds"),
            "seed": config.get("seed"),
            "took_min": seconds / 60,
            "expected_min": None if expected.seconds is None else expected.seconds / 60,
            "from_runs": expected.runs,
        })  # fmt: skip
    return rows


def summary(rows: list[dict]) -> dict:
    """The ratio expected / took over the runs it could time: its median and the median of
    its distance from 1 (as a factor: 1.2 is 20 % off either way)."""
    ratios = [r["expected_min"] / r["took_min"] for r in rows if r["expected_min"] is not None]
    if not ratios:
        return {"timed": 0, "of": len(rows)}
    off = [math.exp(abs(math.log(x))) for x in ratios]
    return {
        "timed": len(ratios), "of": len(rows),
        "median_ratio": statistics.median(ratios), "median_factor_off": statistics.median(off),
        "worst_factor_off": max(off),
    }  # fmt: skip


def cost(finished: int, queued: int = 100, kinds: int = 10, calls: int = 5) -> dict:
    """What one forecast costs (GET /api/queue, asked every 15 s by each open run list, and by
    each launch-page dry run): a fresh SQLite database of ``finished`` finished smoke runs of
    ``kinds`` lengths and ``queued`` queued ones, the median of ``calls`` forecasts."""
    import tempfile
    import time

    from sqlalchemy import update

    from backend.forecast import forecast
    from backend.models import Run
    from backend.store import Store, utcnow
    from trainer.presets import preset_config

    with tempfile.TemporaryDirectory() as folder:
        store = Store(f"sqlite:///{folder}/cost.db")
        base = preset_config("smoke").num_updates
        configs = [
            preset_config("smoke", seed=i, num_updates=base + i % kinds) for i in range(finished)
        ]
        ids = store.create_runs(configs)
        with store.write() as s:
            s.execute(
                update(Run).where(Run.id.in_(ids))
                .values(status="finished", trained_seconds=600.0, finished_at=utcnow())
            )  # fmt: skip
        store.create_runs([preset_config("smoke", seed=i) for i in range(queued)])
        store.worker_alive("bench", max_parallel=2)
        seconds = []
        for _ in range(calls):
            began = time.perf_counter()
            forecast(store, heartbeat_timeout=60)
            seconds.append(time.perf_counter() - began)
    return {"finished": finished, "queued": queued, "kinds": kinds,
            "median_seconds": statistics.median(seconds)}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--db", help="the database URL of the finished runs")
    parser.add_argument(
        "--imported", action="store_true", help="count runs imported from bundles too"
    )
    parser.add_argument(
        "--cost", type=int, metavar="N", help="instead: time one forecast over N finished runs"
    )
    parser.add_argument("--json", help="also write the results here")
    args = parser.parse_args()
    from backend.store import Store

    if args.cost:
        result = cost(args.cost)
        print(f"{args.cost} finished + {result['queued']} queued runs: one forecast in"
              f" {1000 * result['median_seconds']:.0f} ms")  # fmt: skip
        save({"machine": describe(), "cost": result}, args.json)
        return
    if not args.db:
        parser.error("--db (or --cost N) is required")
    rows = replay(Store(args.db), args.imported)
    if not rows:
        raise SystemExit(
            f"no run of {args.db} trained here or finished in one attempt: nothing to replay"
        )
    print("  # | fusion     | sounds  | seed | took    | expected | ratio | from")
    for i, r in enumerate(rows, 1):
        expected = r["expected_min"]
        said = "      -" if expected is None else f"{expected:5.0f} min"
        ratio = "    -" if expected is None else f"{expected / r['took_min']:5.2f}"
        basis = (
            "-" if expected is None else f"{r['from_runs']} run{'s' if r['from_runs'] > 1 else ''}"
        )
        print(
            f"{i:3d} | {r['fusion']:<10} | {r['sounds']:<7} | {r['seed']:>4} | "
            f"{r['took_min']:3.0f} min | {said:>8} | {ratio} | {basis}"
        )
    result = summary(rows)
    if result["timed"]:
        print(
            f"{result['timed']} of {result['of']} timed: median ratio {result['median_ratio']:.2f},"
            f" off by a factor {result['median_factor_off']:.2f} at the median,"
            f" {result['worst_factor_off']:.2f} at worst"
        )
    save({"machine": describe(), "summary": result, "rows": rows}, args.json)


if __name__ == "__main__":
    main()
