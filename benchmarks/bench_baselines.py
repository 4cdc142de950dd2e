"""The agents that need no training, on every fixed episode: Random and the Direction Follower.

    python benchmarks/bench_baselines.py [--dataset replica-like] [--json FILE]

For heard and unheard sounds, on val (500) and test (1,000): SoundSpaces' Random agent (uniform
MOVE_FORWARD / TURN_LEFT / TURN_RIGHT, STOP on the goal) and the Direction Follower (a direction
predictor trained on the train split's audio, once per sound split, then a graph planner k m
toward the predicted source). SR / SPL / SNA in % with their 95 % Student-t interval over
episodes, and the minutes each row took. One run of this script gives the rows of
docs/BENCHMARKS.md "Baselines"; it names the machine it ran on.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from machine import describe, save

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

METRICS = {"sr": "success", "spl": "spl", "sna": "sna"}


def row(agent: str, split: str, sounds: str, infos: list[dict], minutes: float) -> dict:
    from trainer.stats import episode_intervals

    out = {"agent": agent, "split": split, "sounds": sounds, "episodes": len(infos)}
    intervals = episode_intervals(infos, list(METRICS.values()))
    for name, key in METRICS.items():
        out[name], out[f"{name}_ci95"] = 100 * intervals[key].mean, 100 * intervals[key].half
    out["minutes"] = minutes
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--dataset", default="replica-like")
    parser.add_argument("--json", help="also write the rows to this file")
    args = parser.parse_args()
    from tqdm import tqdm

    from trainer.direction_follower import run_direction_follower, train_direction_predictor
    from trainer.sim import resolve_dataset
    from trainer.sim.agents import run_agent

    try:
        dataset = resolve_dataset(args.dataset)  # a bad name fails before any work
    except ValueError as exc:
        parser.error(str(exc))
    rows = []
    for sounds in ("heard", "unheard"):
        t = time.perf_counter()
        predictor = train_direction_predictor(args.dataset, sounds, seed=0)
        trained = (time.perf_counter() - t) / 60
        print(f"direction predictor ({sounds}): {trained:.1f} min", flush=True)
        for split in ("val", "test"):
            for agent in ("Random", "Direction Follower"):
                t = time.perf_counter()
                n = len(dataset.episodes(split, sounds))  # the fixed episodes of the split
                with tqdm(total=n, desc=f"{agent} {split}/{sounds}", leave=False) as bar:
                    if agent == "Random":
                        infos = run_agent(
                            "random", args.dataset, split, sounds, progress=bar.update
                        )
                    else:
                        infos = run_direction_follower(
                            args.dataset, split, sounds, predictor=predictor, progress=bar.update
                        )
                rows.append(row(agent, split, sounds, infos, (time.perf_counter() - t) / 60))
                r = rows[-1]
                print(
                    f"{agent:>18} {split:>4}/{sounds:<7} SR {r['sr']:5.1f} ± {r['sr_ci95']:3.1f}"
                    f"  SPL {r['spl']:5.1f} ± {r['spl_ci95']:3.1f}"
                    f"  SNA {r['sna']:5.1f} ± {r['sna_ci95']:3.1f}  ({r['minutes']:.1f} min)",
                    flush=True,
                )
    machine = describe()
    print("machine:", json.dumps(machine))
    save({"machine": machine, "rows": rows}, args.json)


if __name__ == "__main__":
    main()
