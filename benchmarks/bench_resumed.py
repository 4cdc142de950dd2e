"""End-to-end training speed of a trained policy, split into PPO, env steps and forwards.

    python benchmarks/bench_resumed.py RUN_DIR [--updates 8]

Copies the last checkpoint of ``RUN_DIR`` (a replica-depth-concat-quick run) into a scratch
folder, resumes it for ``--updates`` more updates and prints the mean ``perf/fps`` of all but
the first and the seconds per update spent in ``ppo_update``, ``AudioGoalVectorEnv.step`` and
``AudioNavPolicy.act`` (docs/BENCHMARKS.md, "Training throughput"). A trained policy visits the
scene as training does late in a run, which a fresh network does not. Set $AVNAV_SIM_THREADS
to compare simulator threads.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

from machine import describe
from scratch import scratch_folder


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("run", type=Path)
    parser.add_argument("--updates", type=int, default=8)
    parser.add_argument("--preset", default="replica-depth-concat-quick")
    args = parser.parse_args()
    import trainer.train as train_module
    from trainer.checkpoint import list_checkpoints
    from trainer.models.policy import AudioNavPolicy
    from trainer.presets import preset_config
    from trainer.sim.env import AudioGoalVectorEnv
    from trainer.tracking import JsonlSink

    spent = {"ppo": 0.0, "env": 0.0, "act": 0.0}

    def timed(name, fn):
        def wrapper(*a, **k):
            t = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[name] += time.perf_counter() - t

        return wrapper

    train_module.ppo_update = timed("ppo", train_module.ppo_update)
    AudioGoalVectorEnv.step = timed("env", AudioGoalVectorEnv.step)
    AudioNavPolicy.act = timed("act", AudioNavPolicy.act)

    found = list_checkpoints(args.run)
    if not found:
        parser.error(f"{args.run} has no checkpoints")
    update, path = found[-1]
    out = scratch_folder("avnav-bench-resumed-")
    (out / "checkpoints").mkdir()
    shutil.copy(path, out / "checkpoints" / path.name)
    shutil.copy(args.run / "checkpoints.jsonl", out / "checkpoints.jsonl")
    config = preset_config(
        args.preset,
        num_updates=update + args.updates,
        eval_episodes=1,
        eval_interval=0,
        checkpoint_interval=10_000,
    )
    fps, marks = [], []

    def on_update(_u, values):
        fps.append(values["perf/fps"])
        marks.append(dict(spent))

    train_module.train(config, out, JsonlSink(out), resume=True, on_update=on_update)
    # The last update also plays the final evaluation episode: leave it and the first out.
    n = len(marks) - 2
    per_update = {k: (marks[-2][k] - marks[0][k]) / n for k in spent}
    result = {"machine": describe(), "fps": sum(fps[1:]) / (len(fps) - 1),
              "seconds_per_update": per_update, "all": fps}  # fmt: skip
    print(json.dumps(result))


if __name__ == "__main__":
    main()
