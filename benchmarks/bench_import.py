"""Importing TensorBoard event files (results in docs/BENCHMARKS.md, "Imports").

    python benchmarks/bench_import.py [--scalars 1000000] [--tags 10] [--step-every 1]
                                      [--stock] [--json F]

Writes an event folder of ``--scalars`` scalars (``--tags`` tags, one Event per scalar with
its ``simple_value``, the records torch's ``SummaryWriter.add_scalar`` writes; built here with
TensorBoard's protobuf classes because SummaryWriter itself takes ~60 us a scalar, a minute
for a million), then imports it with ``avnav import tensorboard`` into a fresh SQLite database
in a temporary folder, and imports it again (every point already there). ``--step-every``
spaces the steps (1: an iteration counter; 7,500: SoundSpaces' frames between two logged
updates, where every point is a rollup bucket of its own). ``--stock`` also times reading the
same files with TensorBoard's stock ``EventFileLoader`` (pure-Python CRC) for comparison.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from machine import describe, report  # noqa: E402


def write_events(folder: Path, scalars: int, tags: int, every: int) -> float:
    """An event file of ``scalars`` scalars in ``tags`` tags; the seconds it took."""
    from tensorboard.compat.proto import event_pb2

    from backend.importers.events import frame

    t = time.perf_counter()
    folder.mkdir(parents=True, exist_ok=True)
    names = [f"bench/tag{i}" for i in range(tags)]
    with open(folder / "events.out.tfevents.1700000000.bench.1.0", "wb") as f:
        f.write(frame(event_pb2.Event(wall_time=1.7e9, file_version="brain.Event:2")
                      .SerializeToString()))  # fmt: skip
        out = []
        for i in range(scalars // tags):
            for name in names:
                ev = event_pb2.Event(wall_time=1.7e9 + i, step=i * every)
                ev.summary.value.add(tag=name, simple_value=(i % 1000) / 1000)
                out.append(frame(ev.SerializeToString()))
            if len(out) >= 100_000:
                f.write(b"".join(out))
                out = []
        f.write(b"".join(out))
    return time.perf_counter() - t


def stock_read(folder: Path) -> tuple[int, float]:
    from tensorboard.backend.event_processing import event_file_loader

    t = time.perf_counter()
    n = 0
    for path in sorted(folder.glob("events.out.tfevents.*")):
        for ev in event_file_loader.EventFileLoader(str(path)).Load():
            n += len(ev.summary.value)
    return n, time.perf_counter() - t


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--scalars", type=int, default=1_000_000)
    p.add_argument("--tags", type=int, default=10)
    p.add_argument("--step-every", type=int, default=1)
    p.add_argument("--stock", action="store_true", help="also time TensorBoard's own loader")
    p.add_argument("--json", help="also write the result here")
    args = p.parse_args()

    from backend.cli import main as avnav
    from backend.store import Store

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "tb"
        written = write_events(folder, args.scalars, args.tags, args.step_every)
        url = f"sqlite:///{tmp}/experiments.db"
        Store(url)  # created and migrated before the clock starts
        os.environ["AVNAV_DATABASE_URL"] = url
        t = time.perf_counter()
        assert avnav(["import", "tensorboard", str(folder)]) == 0
        first = time.perf_counter() - t
        t = time.perf_counter()
        assert avnav(["import", "tensorboard", str(folder)]) == 0
        again = time.perf_counter() - t
        store = Store(url)
        (run,) = store.list_runs()
        stored = len(store.series(run.id, "bench/tag0"))
        assert stored == args.scalars // args.tags, stored
        result = {
            "benchmark": "import tensorboard",
            "machine": describe(),
            "scalars": args.scalars // args.tags * args.tags,
            "tags": args.tags,
            "step_every": args.step_every,
            "event_bytes": sum(p.stat().st_size for p in folder.iterdir()),
            "write_s": round(written, 2),
            "import_s": round(first, 2),
            "scalars_per_s": round(args.scalars / first),
            "reimport_s": round(again, 2),
        }
        if args.stock:
            n, seconds = stock_read(folder)
            result["stock_loader_read_s"] = round(seconds, 2)
            result["stock_loader_scalars_per_s"] = round(n / seconds)
    report(result, args.json)


if __name__ == "__main__":
    main()
