"""Write a study's results table (test SPL / SR / SNA and the modality probes, as
``GET /api/aggregate/table`` answers for its finished runs) to a JSON file, without run ids.

    python scripts/study_table.py --tag study:crfn-quick-v1 --out results/crfn-quick-v1/table.json

The shipped study's table is written from the database its runs trained in; the test
tests/test_shipped_study.py imports the shipped bundles into a fresh database and checks that
the same table comes out (ids differ between databases, numbers must not).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def study_table(store, tag: str) -> dict:
    """{"test": table, "probe-audio": ..., "probe-visual": ...} of the tag's finished runs."""
    from backend import aggregate

    runs = [r for r in store.list_runs("finished") if tag in (r.tags or []) and not r.archived_at]
    runs.sort(key=lambda r: (r.config["sounds"], r.config["fusion"], r.seed))
    out = {}
    for name, blank in (("test", None), ("probe-audio", "audio"), ("probe-visual", "visual")):
        out[name] = without_ids(aggregate.results_table(store, runs, "test", blank))
    return out


def without_ids(data):
    """The table with its run id lists (and per-episode values) left out."""
    if isinstance(data, dict):
        return {k: without_ids(v) for k, v in data.items() if k not in ("runs", "_per_episode")}
    if isinstance(data, list):
        return [without_ids(v) for v in data]
    return data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tag", required=True)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    from backend.settings import load_settings
    from backend.store import Store

    table = study_table(Store(load_settings().database_url), args.tag)
    Path(args.out).write_text(json.dumps(table, indent=1, sort_keys=True) + "\n")
    print(f"{args.out}: {sum(len(t['rows']) for t in table.values())} rows")


if __name__ == "__main__":
    main()
