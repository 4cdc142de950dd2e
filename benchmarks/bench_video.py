"""Episode video export time (backend/video.py): a 100-step episode as MP4, side by side, GIF.

    python benchmarks/bench_video.py [--dataset replica-like] [--steps 100] [--json FILE]

A random walk of ``--steps`` steps on the first val episode (a trained agent's path costs the
same per step: every step is a view, a map, a clip and a frame), rendered as the API renders
it: first in a fresh process (the simulator's views and RIRs of the scene read from its disk
cache, or computed on a first run: the "first" row), then again (what a second export of the
same run costs: its views and sounds in memory). Wall seconds and the process's CPU seconds
(all its threads, x264's included), so a loaded machine's numbers can be read too.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from machine import describe, report

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def random_walk(dataset: str, steps: int):
    """A walk of ``steps`` poses (start included) that never stops: turns and moves at random."""
    import numpy as np

    from trainer.sim import AudioGoalEnv

    env = AudioGoalEnv(dataset=dataset, split="val", visual="none", audio=False,
                       max_episode_steps=steps - 1)  # fmt: skip
    ep = env.core.fixed_episodes[0]
    env.reset(options={"episode_id": ep.episode_id})
    rng = np.random.default_rng(0)
    while True:
        _, _, terminated, truncated, info = env.step(int(rng.integers(1, 4)))
        if terminated or truncated:
            break
    return ep, info


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--dataset", default="replica-like")
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--fps", type=int, default=4)
    parser.add_argument("--json")
    args = parser.parse_args()
    from backend.video import Walk, render

    ep, info = random_walk(args.dataset, args.steps)
    walk = Walk(
        label="CRFN #1", dataset=args.dataset, split="val", sounds="heard",
        episode_id=ep.episode_id, scene_id=ep.scene_id, spl=float(info["spl"]),
        trajectory=tuple(map(tuple, info["trajectory"][: args.steps])),
        shortest_path=tuple(map(tuple, info["shortest_path"])),
    )  # fmt: skip
    other = Walk(**{**walk.__dict__, "label": "AV-Nav #2"})
    result: dict = {"machine": describe(), "load_average": os.getloadavg(),
                    "dataset": args.dataset, "steps": walk.steps, "fps": args.fps}  # fmt: skip
    rows = []
    for name, walks, fmt in (
        ("mp4, first", [walk], "mp4"),
        ("mp4", [walk], "mp4"),
        ("mp4 side by side", [walk, other], "mp4"),
        ("gif side by side", [walk, other], "gif"),
        ("webp", [walk], "webp"),
    ):
        wall, cpu = time.perf_counter(), time.process_time()
        body = render(walks, fmt, "depth", args.fps)
        row = {
            "export": name,
            "wall_s": round(time.perf_counter() - wall, 2),
            "cpu_s": round(time.process_time() - cpu, 2),
            "mb": round(len(body) / 1e6, 2),
        }
        rows.append(row)
        print(row, flush=True)
    result["rows"] = rows
    report(result, args.json)


if __name__ == "__main__":
    main()
