"""How right the queue's forecast was: each finished run's duration against what the forecast
(backend/forecast.py) would have said when it was claimed, from the runs finished before it.

    python benchmarks/bench_forecast.py --db sqlite:////path/experiments.db [--imported]
        [--json OUT]

Every finished run is taken in the order it started (what it took: the seconds its attempts
trained); its expected duration
is ``Durations.expected`` over the runs that had finished by then (as the queue saw them), next
to the wall-clock it really took. ``--imported`` also counts runs imported from bundles, which
keep the timestamps of the machine that trained them (the queue leaves them out, since that
machine may not be this one).
"""

from __future__ import annotations

import argparse
import math
import statistics

from machine import describe, save


def replay(store, imported: bool = False) -> list[dict]:
    """One row per timed run: what the forecast expected of it, what it took."""
    from backend.forecast import Durations, durations

    runs = durations(store, imported, latest=None)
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--db", required=True, help="the database URL of the finished runs")
    parser.add_argument(
        "--imported", action="store_true", help="count runs imported from bundles too"
    )
    parser.add_argument("--json", help="also write the results here")
    args = parser.parse_args()
    from backend.store import Store

    rows = replay(Store(args.db), args.imported)
    if not rows:
        raise SystemExit(f"no run of {args.db} finished in one attempt: nothing to replay")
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
