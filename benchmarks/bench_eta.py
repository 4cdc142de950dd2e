"""How right a run's ETA was: finished runs' own timings replayed through trainer.time_left.

    python benchmarks/bench_eta.py --db sqlite:////path/experiments.db --runs 10 12 [--json OUT]

For each run (one that trained in one attempt, with its run folder's worker.log), the script
rebuilds when each update ended and each evaluation began and ended (the metric points' wall
times, seconds late at most; the final evaluation's phases from the log), feeds those events
to ``TimeLeft`` on a clock it sets, as the trainer would have, with each evaluation's episodes
counted as they ended (their stored lengths played 32 side by side, as an evaluation plays
them, so the short ones end first; evenly over the phase if its records are not all there),
and compares the ETA at shares of the run's wall time with the
time the run really had left (before the first update ended: nothing said). Next to it, the
ETA the dashboard showed before (the training updates left at the last update's frames/s,
nothing for evaluations).
"""

from __future__ import annotations

import argparse
import heapq
import json
import re
import statistics
from datetime import UTC, datetime, timedelta
from pathlib import Path

from machine import describe, save

SHARES = (0.05, 0.1, 0.25, 0.5, 0.75, 0.9, 0.97)
COUNTS = 20  # counts per evaluation phase, evenly spread over it
FINAL = re.compile(r"^(\d\d:\d\d:\d\d) (test|modality probe \((audio|visual) blanked\)): ")


def points(store, run_id: int) -> dict[str, dict[int, tuple[float, float]]]:
    """{key: {update: (value, wall_time)}} of the run's metric points."""
    from sqlalchemy import select

    from backend.models import MetricPoint

    out: dict[str, dict[int, tuple[float, float]]] = {}
    with store.read() as s:
        rows = s.execute(
            select(MetricPoint.key, MetricPoint.update, MetricPoint.value, MetricPoint.wall_time)
            .where(MetricPoint.run_id == run_id)
            .order_by(MetricPoint.id)
        )
        for key, update, value, wall in rows:
            out.setdefault(key, {})[update] = (value, wall)
    return out


def final_starts(log: Path, near: float) -> list[float]:
    """Start times (epoch) of the final evaluation's phases, from the log's HH:MM:SS (UTC)
    stamps, each taken on the day that puts it nearest ``near``."""
    starts = []
    for line in log.read_text().splitlines():
        m = FINAL.match(line)
        if m:
            day = datetime.fromtimestamp(near, UTC).date()
            stamp = datetime.combine(day, datetime.strptime(m.group(1), "%H:%M:%S").time(), UTC)
            candidates = [stamp + timedelta(days=d) for d in (-1, 0, 1)]
            starts.append(min((c.timestamp() for c in candidates), key=lambda t: abs(t - near)))
    return starts


def episode_steps(run_dir: Path) -> dict[int, float]:
    """Mean length of the training episodes logged up to each logging update (last 20)."""
    lengths: list[int] = []
    out = {}
    with open(run_dir / "episodes.jsonl") as f:
        for line in f:
            e = json.loads(line)
            if e.get("kind") == "train":
                lengths.append(e["num_steps"])
                out[e["update"]] = statistics.fmean(lengths[-20:])
    return out


def played_steps(store, run_id: int) -> dict[tuple, list[list[int]]]:
    """The evaluation episodes' lengths, per draw in the order stored, by (split, checkpoint
    update or None for the test, blank)."""
    from sqlalchemy import select

    from backend.models import Episode

    out: dict[tuple, dict[int, list[int]]] = {}
    with store.read() as s:
        rows = s.execute(
            select(Episode.split, Episode.checkpoint_update, Episode.blank, Episode.draw,
                   Episode.num_steps)
            .where(Episode.run_id == run_id, Episode.kind == "eval")
            .order_by(Episode.id)
        )  # fmt: skip
        for split, update, blank, draw, steps in rows:
            key = (split, update if split == "val" else None, blank)
            out.setdefault(key, {}).setdefault(draw or 0, []).append(steps)
    return {k: [v[d] for d in sorted(v)] for k, v in out.items()}


def finish_shares(draws: list[list[int]], envs: int) -> list[float]:
    """When each episode of a phase ends, as shares of the phase's time: each draw's episodes
    handed in order to ``envs`` rows that play side by side (as play_episodes does), an episode
    taking as long as its steps, the draws one after another."""
    ends, offset = [], 0
    for steps in draws:
        rows = [0] * min(envs, len(steps))
        heapq.heapify(rows)
        finished = []
        for n in steps:
            t = heapq.heappop(rows) + n
            finished.append(t)
            heapq.heappush(rows, t)
        ends += [offset + t for t in sorted(finished)]
        offset += max(finished)
    return [t / offset for t in ends] if offset else []


def timeline(store, run) -> tuple[list[tuple], float]:
    """The run's events in time order and its end: ("update", t, u, seconds), ("begin", t,
    kind, total, index), ("count", t, done)."""
    from trainer.config import make_config
    from trainer.evaluate import EVAL_ENVS
    from trainer.train import _final_episodes, _fixed, final_blanks

    config = make_config(run.config)
    p = points(store, run.id)
    lengths = played_steps(store, run.id)
    ended = {u: wall for u, (_, wall) in p["perf/fps"].items()}
    seconds = {u: p["perf/rollout_seconds"][u][0] + p["perf/update_seconds"][u][0] for u in ended}
    val_end = {u: wall for u, (_, wall) in p["val/spl"].items()}
    val_seconds = {u: v for u, (v, _) in p["perf/eval_seconds"].items()}
    n = config.num_updates
    end = val_end[n]  # logged once the final evaluation is in
    val_episodes = _fixed(config, "val", config.eval_episodes)
    finals = _final_episodes(config)
    events: list[tuple] = []

    def phase(kind, total, index, began, ended_at, key):
        """A phase's counts: as its stored episodes' lengths say they ended, else evenly."""
        events.append(("begin", began, kind, total, index))
        shares = finish_shares(lengths.get(key, []), EVAL_ENVS)
        if len(shares) != total:
            shares = [k / COUNTS for k in range(1, COUNTS + 1)]
        for k, share in enumerate(shares, 1):
            done = k if len(shares) == total else total * k // COUNTS
            events.append(("count", began + (ended_at - began) * share, done))

    for u in sorted(ended):
        events.append(("update", ended[u], u, seconds[u]))
        if u in val_seconds:
            began = val_end[u] - val_seconds[u] if u < n else ended[u]
            phase("val", val_episodes, 0, began, began + val_seconds[u], ("val", u, None))
    starts = final_starts(Path(run.run_dir) / "worker.log", end)
    if len(starts) != len(finals):
        found = f"{len(starts)} final phases in worker.log, not {len(finals)}"
        raise SystemExit(f"run {run.id}: {found}")
    phases = zip(starts, finals, final_blanks(config), strict=True)
    for i, (began, total, blank) in enumerate(phases):
        ended_at = starts[i + 1] if i + 1 < len(starts) else end
        phase("final", total, i, began, ended_at, ("test", None, blank))
    # A point's wall time is when the database sink wrote it (a few seconds late at most) and
    # the log's stamps are whole seconds: no event is taken to come before the one it follows.
    for i in range(1, len(events)):
        if events[i][1] < events[i - 1][1]:
            events[i] = (events[i][0], events[i - 1][1], *events[i][2:])
    return events, end


def replay(store, run) -> dict:
    from trainer.config import make_config
    from trainer.train import time_left

    config = make_config(run.config)
    events, end = timeline(store, run)
    steps = episode_steps(Path(run.run_dir))
    clock = [0.0]
    left = time_left(config, now=lambda: clock[0])
    left.at(0)
    start = events[0][1] - events[0][3]  # training began one update before the first ended
    old = None  # the old ETA: updates left x frames per update / the last update's frames/s
    said = []  # (t, new ETA, old ETA)
    for event in events:
        clock[0] = event[1]
        if event[0] == "update":
            _, t, u, secs = event
            known = [s for k, s in steps.items() if k <= u]
            left.trained(u, secs, known[-1] if known else None)
            old = (config.num_updates - u) * secs
        elif event[0] == "begin":
            left.begin(event[2], event[3], event[4])
        else:
            left.played(event[2])
        said.append((clock[0], left.seconds(), old))
    total = end - start
    rows = []
    for share in SHARES:
        t = start + share * total
        at = max((s for s in said if s[0] <= t), key=lambda s: s[0], default=(t, None, None))
        actual = end - t
        rows.append(
            {
                "share": share,
                "actual_min": actual / 60,
                "eta_min": None if at[1] is None else at[1] / 60,
                "old_eta_min": None if at[2] is None else at[2] / 60,
            }
        )
    return {"run": run.id, "name": run.name, "total_min": total / 60, "rows": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--db", required=True, help="the database URL of the finished runs")
    parser.add_argument("--runs", type=int, nargs="+", required=True)
    parser.add_argument("--json", help="also write the results here")
    args = parser.parse_args()
    from backend.store import Store

    store = Store(args.db)
    results = []
    for run_id in args.runs:
        run = store.get_run(run_id)
        if run is None or run.status != "finished":
            raise SystemExit(f"run {run_id} is not a finished run of {args.db}")
        if run.attempts != 1:
            raise SystemExit(f"run {run_id} trained in {run.attempts} attempts: replay needs one")
        results.append(replay(store, run))
    for r in results:
        print(f"run {r['run']} ({r['name']}): {r['total_min']:.0f} min")
        print("  share of the run | time left | ETA now | ratio | ETA before (training only)")
        for row in r["rows"]:
            eta, old = row["eta_min"], row["old_eta_min"]
            ratio = "-" if eta is None else f"{eta / row['actual_min']:.2f}"
            print(
                f"  {100 * row['share']:5.0f} % | {row['actual_min']:6.1f} min | "
                + ("     - " if eta is None else f"{eta:6.1f}")
                + f" min | {ratio} | "
                + ("-" if old is None else f"{old:.1f} min")
            )
    save({"machine": describe(), "results": results}, args.json)


if __name__ == "__main__":
    main()
