"""How fast the study's pages answer: the results endpoints on the shipped study's bundles.

    python benchmarks/bench_results.py [--bundles results/crfn-quick-v1] [--repeats 10] [--json OUT]

Imports the bundles into a fresh SQLite database (a study run holds 9,000 evaluated test
episodes: 3 draws of 1,000, and as many for each modality probe) and times, in process through
FastAPI's TestClient, what the Compare page asks for: the results table (normal and both
probes), the paired comparison of CRFN against AV-Nav, the runs' batch and one run's
evaluations. Reports p50 / p95 per endpoint in milliseconds.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from latency import percentiles
from machine import describe, report
from scratch import scratch_api_env


def evaluated(store) -> int:
    """Evaluated episodes stored (test, probes included)."""
    from sqlalchemy import func, select

    from backend.models import Episode

    with store.read() as s:
        return s.scalar(select(func.count()).where(Episode.kind == "eval"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--bundles", default="results/crfn-quick-v1")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--json")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    bundles = Path(args.bundles)
    if not (bundles / "manifest.json").is_file():
        parser.error(f"--bundles {bundles}: no manifest.json there (a folder of result bundles)")
    scratch_api_env("avnav-bench-results-")
    os.environ["AVNAV_ALLOWED_HOSTS"] = "testserver"  # TestClient's Host header
    from fastapi.testclient import TestClient

    from backend.api.app import create_app
    from backend.bundles import import_bundles
    from backend.settings import load_settings

    app = create_app(load_settings())
    t = time.perf_counter()
    import_bundles(app.state.store, bundles)
    import_s = time.perf_counter() - t
    runs = app.state.store.list_runs()
    ids = ",".join(str(r.id) for r in runs)
    by_fusion: dict[str, list[int]] = {}
    for r in runs:
        by_fusion.setdefault(r.config["fusion"], []).append(r.id)
    crfn, concat = (",".join(map(str, by_fusion.get(f, []))) for f in ("crfn", "concat"))
    asks = {
        "table (test)": ("/api/aggregate/table", {"runs": ids, "split": "test"}),
        "table (audio probe)": ("/api/aggregate/table", {"runs": ids, "blank": "audio"}),
        "table (visual probe)": ("/api/aggregate/table", {"runs": ids, "blank": "visual"}),
        "paired: crfn - concat": ("/api/compare", {"a": crfn, "b": concat, "split": "test"}),
        "runs batch": ("/api/runs/batch", {"ids": ids}),
        "one run's evaluations (test)": (f"/api/runs/{runs[0].id}/evaluations", {"split": "test"}),
    }
    timings: dict[str, dict] = {}
    with TestClient(app) as client:
        for name, (path, params) in asks.items():
            seconds = []
            for _ in range(args.repeats + 1):  # the first: caches warm, not counted
                t = time.perf_counter()
                r = client.get(path, params=params)
                seconds.append(time.perf_counter() - t)
                if r.status_code != 200:
                    raise SystemExit(f"{path} {params}: {r.status_code} {r.text[:300]}")
            timings[name] = percentiles(seconds[1:])
    report(
        {
            "machine": describe(),
            "bundles": str(bundles),
            "runs": len(runs),
            "evaluated_episodes": evaluated(app.state.store),
            "import_s": import_s,
            "endpoints": timings,
        },
        args.json,
    )


if __name__ == "__main__":
    main()
