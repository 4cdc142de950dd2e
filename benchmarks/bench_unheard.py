"""Unheard training end to end, the code before issue 41 against the code now (its first goal).

    python benchmarks/bench_unheard.py [--old REV] [--reps 3] [--updates 10] [--json F]

Each repetition trains the replica-like quick preset on unheard sounds, cold (fresh process,
no store), once in a git worktree of ``--old`` (default: the commit before the issue's first
change) and once in this tree, alternating which goes first; repetition r uses training seed r.
Then, in the same invocation, a heard run of this tree on warm observations (a first pass of
the same run fills the process's caches; the second, on the same seed, replays its episodes:
what a store prewarmed for heard training serves, read from memory). Reported per run: the
mean ``perf/fps`` of the updates after the first (which pays the process's start), and for
this tree the share of the wall time spent waiting on the simulator
(``system/sim_wait_share``, sampled every update). Goals (docs/BENCHMARKS.md): unheard now
>= 3x unheard before, and >= 0.5 of heard; the share < 15 %.

Run it with nothing else on the machine: a niced background training slows every foreground
torch process (docs/BENCHMARKS.md).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from machine import describe, save

ROOT = Path(__file__).resolve().parents[1]
# The parent of cd5e3d1, the issue's first change (RIR tables and the batched sound part).
BEFORE_ISSUE_41 = "cd5e3d1^"
PRESET = "replica-depth-crfn-quick"

# Runs inside the tree under test (cwd first on sys.path), so it may use only what both trees
# have: preset_config, train(config, out, tracker, on_update=...), JsonlSink.
TRAIN = """
import json, shutil, sys, tempfile
from trainer.presets import preset_config
from trainer.tracking import JsonlSink
from trainer.train import train
preset, sounds, seed, updates, passes = sys.argv[1], sys.argv[2], int(sys.argv[3]), \\
    int(sys.argv[4]), int(sys.argv[5])
for _ in range(passes):  # every pass but the last only fills the caches (heard warm)
    fps, share = [], []
    def seen(update, values):
        if update > 1:
            fps.append(values["perf/fps"])
            if "system/sim_wait_share" in values:
                share.append(values["system/sim_wait_share"])
    config = preset_config(preset, sounds=sounds, seed=seed, num_updates=updates + 1,
                           eval_interval=0, test_episodes=0, checkpoint_interval=10**6)
    out = tempfile.mkdtemp(prefix="avnav-bench-unheard-")
    train(config, out, JsonlSink(out), on_update=seen)
    shutil.rmtree(out, ignore_errors=True)
print(json.dumps({"fps": sum(fps) / len(fps),
                  "sim_share": sum(share) / len(share) if share else None}))
"""


def train_in(
    tree: Path, preset: str, sounds: str, seed: int, updates: int, passes: int = 1
) -> dict:
    """One fresh process of ``tree`` training ``preset``; its result line as a dict."""
    with tempfile.TemporaryDirectory(prefix="avnav-bench-unheard-cache-") as cache:
        env = os.environ | {
            "AVNAV_CACHE": cache,  # cold: no store
            # A system sample (the share) every update that lasts longer than this.
            "AVNAV_SYSTEM_INTERVAL": "0.05",
            "PYTHONPATH": str(tree),
        }
        done = subprocess.run(
            [sys.executable, "-c", TRAIN, preset, sounds, str(seed), str(updates), str(passes)],
            cwd=tree,
            env=env,
            capture_output=True,
            text=True,
        )
    if done.returncode != 0:
        raise SystemExit(f"bench_unheard: training in {tree} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def in_turn(rep: int, trees: list) -> list:
    """The trees in repetition ``rep``'s order: alternated, so that neither is always first
    (a machine warms up, or another process starts, within an invocation)."""
    return trees if rep % 2 == 0 else trees[::-1]


def worktree(rev: str, parent: Path) -> Path:
    """A detached git worktree of ``rev`` under ``parent`` (removed by ``main``); worktrees of
    earlier invocations that were killed before they removed theirs are pruned first."""
    subprocess.run(["git", "-C", str(ROOT), "worktree", "prune"], check=False)
    path = parent / "tree"
    done = subprocess.run(
        ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(path), rev],
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        raise SystemExit(f"bench_unheard: cannot check out --old {rev!r}: {done.stderr.strip()}")
    return path


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--old", default=BEFORE_ISSUE_41, help="the revision to compare with")
    parser.add_argument("--reps", type=int, default=3, help="repetitions (seeds 0, 1, ...)")
    parser.add_argument("--updates", type=int, default=10, help="measured updates per run")
    parser.add_argument("--preset", default=PRESET, help="the preset trained (tests: smoke)")
    parser.add_argument("--json", help="also write the results to this file")
    args = parser.parse_args()
    if args.reps < 1 or args.updates < 1:
        parser.error("--reps and --updates must be at least 1")
    parent = Path(tempfile.mkdtemp(prefix="avnav-bench-old-"))
    rows: list[dict] = []
    try:
        old = worktree(args.old, parent)
        for rep in range(args.reps):
            for label, tree in in_turn(rep, [("before", old), ("now", ROOT)]):
                result = train_in(tree, args.preset, "unheard", rep, args.updates)
                rows.append({"tree": label, "sounds": "unheard", "seed": rep} | result)
                print(
                    f"rep {rep} {label:6s} unheard {result['fps']:7.1f} frames/s"
                    + (
                        ""
                        if result["sim_share"] is None
                        else f", simulator {result['sim_share']:.0%}"
                    ),
                    flush=True,
                )
        heard = train_in(ROOT, args.preset, "heard", 0, args.updates, passes=2)
        rows.append({"tree": "now", "sounds": "heard", "seed": 0} | heard)
        print(f"heard warm now {heard['fps']:7.1f} frames/s", flush=True)
    finally:
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(parent / "tree")],
            check=False,
            capture_output=True,
        )
        shutil.rmtree(parent, ignore_errors=True)

    def fps(tree: str) -> list[float]:
        return [r["fps"] for r in rows if r["tree"] == tree and r["sounds"] == "unheard"]

    before, now = fps("before"), fps("now")
    shares = [r["sim_share"] for r in rows if r["tree"] == "now" and r["sim_share"] is not None]
    summary = {
        "unheard_before_median": statistics.median(before),
        "unheard_now_median": statistics.median(now),
        "speed_up_per_rep": [n / b for n, b in zip(now, before, strict=True)],
        "unheard_over_heard": statistics.median(now) / heard["fps"],
        "sim_share_now_median": statistics.median(shares) if shares else None,
    }
    print(
        f"unheard: before {summary['unheard_before_median']:.0f}, now "
        f"{summary['unheard_now_median']:.0f} frames/s (medians), speed-up per repetition "
        + ", ".join(f"{s:.2f}x" for s in summary["speed_up_per_rep"])
        + f"; now / heard warm {summary['unheard_over_heard']:.2f}"
    )
    result = {
        "machine": describe(),
        "old": args.old,
        "old_tree": str(parent / "tree"),
        "preset": args.preset,
        "updates": args.updates,
        "rows": rows,
        "summary": summary,
    }
    save(result, args.json)


if __name__ == "__main__":
    main()
