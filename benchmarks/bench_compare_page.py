"""How long the Compare page of the shipped study (24 runs) takes to be complete (issue 43).

The shipped bundles (results/crfn-quick-v1/) are imported into a fresh database, ``avnav serve``
serves it, and headless Chromium opens the study note's Compare link; the clock runs from the
navigation to every panel drawn: the curves (data in the chart), Table 1, both probe tables and
the paired verdict. Each load is a fresh browser context (no HTTP cache). Median of ``--loads``,
with the slowest requests of the last load. Pause the background training first
(``/work/study/pause stop``, then ``cont``).

    PYTHONPATH=. .venv/bin/python benchmarks/bench_compare_page.py --loads 7
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "benchmarks"))

from machine import describe  # noqa: E402
from test_dashboard import CHROMIUM, serving  # noqa: E402

from backend.bundles import import_bundles  # noqa: E402
from backend.store import Store  # noqa: E402

STUDY = ROOT / "results" / "crfn-quick-v1"
# Every panel of the page holds its numbers (the chart's data, not its spinner).
COMPLETE = """() => {
  const chart = document.querySelector('#compare-chart');
  return chart && chart.querySelector('canvas') && !chart.querySelector('.state-loading')
    && document.querySelector('#results tbody tr:not(.empty-row)')
    && document.querySelector('#probe-audio tbody tr')
    && document.querySelector('#probe-visual tbody tr')
    && document.querySelector('#paired-verdict');
}"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--loads", type=int, default=7)
    parser.add_argument("--json", action="store_true", help="one JSON line of the results")
    parser.add_argument("--db", type=Path, help="a database that holds the study already "
                        "(copied first; the import takes minutes on 2 cores)")  # fmt: skip
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{Path(tmp) / 'study.db'}"
        if args.db:
            import sqlite3

            with sqlite3.connect(args.db) as src, sqlite3.connect(Path(tmp) / "study.db") as dst:
                src.backup(dst)
        else:
            import_bundles(Store(url), STUDY, ["shipped", "study:crfn-quick-v1"])
        with serving(url) as base, sync_playwright() as p:
            shipped = json.loads(_get(f"{base}/api/shipped"))
            ids = shipped[0]["run_ids"]
            browser = p.chromium.launch(
                executable_path=CHROMIUM,
                args=["--no-sandbox", "--disable-gpu", "--disable-background-networking"],
            )
            # The study note's link, as a user follows it.
            page = browser.new_page()
            page.goto(f"{base}/#/runs?tag=study:crfn-quick-v1")
            target = page.locator("#study-compare").get_attribute("href")
            page.close()
            times, requests = [], []
            for i in range(args.loads + 1):  # the first warms the server's caches: not counted
                context = browser.new_context(viewport={"width": 1280, "height": 900})
                page = context.new_page()
                seen: list[tuple[str, float]] = []
                page.on(
                    "requestfinished",
                    lambda r, seen=seen: seen.append((r.url, r.timing["responseEnd"])),
                )
                start = time.perf_counter()
                page.goto(f"{base}/{target}")
                try:
                    page.wait_for_function(COMPLETE, timeout=60_000, polling=20)
                except Exception:
                    page.screenshot(path="/tmp/bench-timeout.png", full_page=True)
                    raise
                took = time.perf_counter() - start
                if i:
                    times.append(took)
                else:
                    first = took
                requests = seen
                context.close()
            browser.close()
    result = {
        "runs": len(ids),
        "first_load_s": first,
        "loads": len(times),
        "median_s": statistics.median(times),
        "min_s": min(times),
        "max_s": max(times),
        "machine": describe(),
    }
    if args.json:
        print(json.dumps(result))
        return
    spread = f"min {result['min_s']:.2f}, max {result['max_s']:.2f}"
    print(f"Compare of {len(ids)} runs, complete: median {result['median_s']:.2f} s ({spread}) "
          f"over {len(times)} loads; the first after the server started {first:.2f} s")  # fmt: skip
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")
    print("slowest requests of the last load (ms from their start):")
    api = [(u.split("/", 3)[-1][:90], t) for u, t in requests if "/api/" in u]
    for u, t in sorted(api, key=lambda x: -x[1])[:8]:
        print(f"  {t:8.0f}  {u}")
    print(json.dumps(result["machine"]))


def _get(url: str) -> str:
    import httpx

    return httpx.get(url, timeout=30).text


if __name__ == "__main__":
    main()
