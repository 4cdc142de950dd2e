"""Does a process's memory stay near the simulator's cache budgets? (results: docs/BENCHMARKS.md)

    python benchmarks/bench_memory.py [--workload train|train-unheard|oracle-test-unheard]
                                      [--steps 3000] [--budget-mb 256] [--json FILE]

The training workload's observation demand without the learner: a 16-agent vector env on
replica-like train (random train episodes, so new goals and nodes all the time), random
actions, with the cache budgets set small (``--budget-mb`` each for views, spectrograms and
the goals' RIRs) so that tables are evicted early; ``train-unheard`` the same on unheard train
sounds, where the RIR tables fill too. Prints the process's resident memory every 500 steps next to
the bytes the caches count, and that of the simulator's worker processes (sim_pool.py); with
memory that follows the budget, the last RSS stays near the two budgets plus the scenes, and
does not keep growing.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from machine import describe, save

AGENTS = 16  # envs of the vector env: one agent each


def rss_mb(pid: str = "self") -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def workers_mb() -> dict:
    """The simulator's worker processes (this process's children, sim_pool.py): their resident
    memory summed, and their proportional share (Pss: pages shared with this process, as a
    fork leaves them, counted once over all who map them)."""
    import psutil

    rss = pss = 0.0
    children = psutil.Process().children()
    for child in children:
        try:
            info = child.memory_full_info()
        except psutil.Error:
            continue
        rss, pss = rss + info.rss / 2**20, pss + info.pss / 2**20
    return {"workers": len(children), "workers_rss_mb": rss, "workers_pss_mb": pss}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--budget-mb", type=int, default=256)
    parser.add_argument("--json", help="also write the samples to this file")
    parser.add_argument(
        "--workload",
        choices=("train", "train-unheard", "oracle-test-unheard"),
        default="train",
        help="train: random actions on train episodes (dense tables); train-unheard: the same "
        "with unheard sounds (the goals' RIR tables fill too); oracle-test-unheard: "
        "the shortest-path agent on the test episodes of unheard sounds, a new (goal, sound) "
        "table per episode of which it visits only its path (sparse tables, as evaluation)",
    )
    args = parser.parse_args()
    for var in ("AVNAV_VIEW_CACHE_MB", "AVNAV_AUDIO_CACHE_MB", "AVNAV_RIR_CACHE_MB"):
        os.environ[var] = str(args.budget_mb)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import numpy as np

    from trainer.sim.agents import oracle_action
    from trainer.sim.env import AudioGoalVectorEnv
    from trainer.sim.observations import shared_cache

    oracle = args.workload == "oracle-test-unheard"
    split, sounds = ("test", "unheard") if oracle else ("train", "heard")
    if args.workload == "train-unheard":
        sounds = "unheard"
    env = AudioGoalVectorEnv(
        num_envs=AGENTS,
        dataset="replica-like",
        split=split,
        sounds=sounds,
        visual="none",
        copy=False,
    )
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    samples = []
    t = time.perf_counter()
    for step in range(1, args.steps + 1):
        if oracle:
            env.step(np.array([oracle_action(env.core, i) for i in range(AGENTS)]))
        else:
            env.step(rng.integers(1, 4, size=AGENTS))
        if step % 500 == 0:
            caches = {k: shared_cache(k).nbytes / 2**20 for k in ("views", "audio", "rirs")}
            cached = sum(caches.values())
            sample = {"step": step, "rss_mb": rss_mb(), "cached_mb": cached} | caches
            samples.append(sample | workers_mb())
            print(json.dumps(samples[-1]), flush=True)
    out = {
        "machine": describe(),
        "budget_mb_each": args.budget_mb,
        "seconds": time.perf_counter() - t,
        "samples": samples,
    }
    save(out, args.json)


if __name__ == "__main__":
    main()
