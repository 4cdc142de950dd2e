"""An evaluation's speed by the number of episodes it plays side by side, and its records.

    python benchmarks/bench_eval_envs.py --checkpoint RUN/checkpoints/best.pt \
        [--split test] [--blank audio] [--episodes 256] [--envs 8 32] [--rounds 2] [--json OUT]
    python benchmarks/bench_eval_envs.py --preset replica-depth-concat-quick ...  # fresh weights

Nearly all of an evaluation's time is the network's forward, whose rows per second grow with
the batch, i.e. with ``num_envs`` of ``trainer.evaluate.evaluate``. Each count plays the same
first ``--episodes`` episodes of one draw; the script reports seconds, agent steps per second
and episodes per minute for each, round by round (the counts interleaved, so that a drift of the
machine's speed falls on all of them), and whether every count gave the records of the first,
field for field (they must: an episode's walk is its own; whether this CPU's kernels give a
network row that does not depend on the batch is what the check tells). An unmeasured pass over
the same episodes first loads their scenes and views, so that no count pays for them.
"""

from __future__ import annotations

import argparse
import json
import time

from machine import describe, report


def load(args):
    from trainer.checkpoint import build_policy, load_policy
    from trainer.presets import preset_config

    if args.checkpoint:
        config, policy, _ = load_policy(args.checkpoint)
        return config, policy
    config = preset_config(args.preset, precision="fp32")
    return config, build_policy(config)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--checkpoint", help="a run's checkpoint (best.pt or ckpt_*.pt)")
    source.add_argument("--preset", help="a preset's network with fresh weights")
    parser.add_argument("--split", choices=("val", "test"), default="test")
    parser.add_argument("--blank", choices=("none", "audio", "visual"), default="none")
    parser.add_argument("--episodes", type=int, default=256)
    parser.add_argument("--envs", type=int, nargs="+", default=[8, 32])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--json")
    args = parser.parse_args()
    if args.episodes < 2 or min(args.envs) < 1 or args.rounds < 1:
        parser.error("--episodes must be at least 2, every --envs and --rounds at least 1")
    import torch

    from trainer.evaluate import evaluate

    config, policy = load(args)
    blank = None if args.blank == "none" else args.blank
    play = dict(split=args.split, blank=blank, draws=1)
    # Warm-up: every scene and view these episodes visit.
    evaluate(policy, config, num_episodes=args.episodes, num_envs=max(args.envs), **play)
    result: dict = {
        "machine": describe(),
        "torch_threads": torch.get_num_threads(),
        "source": args.checkpoint or args.preset,
        "split": args.split,
        "blank": args.blank,
        "episodes": args.episodes,
        "rows": [],
    }
    first = None
    for round_, envs in [(r, e) for r in range(args.rounds) for e in args.envs]:
        began = time.perf_counter()
        _, records = evaluate(policy, config, num_episodes=args.episodes, num_envs=envs, **play)
        seconds = time.perf_counter() - began
        steps = sum(len(r.trajectory) for r in records)
        dicts = [r.to_dict() for r in records]
        first = dicts if first is None else first
        row = {
            "round": round_,
            "envs": envs,
            "seconds": round(seconds, 2),
            "agent_steps": steps,
            "steps_per_s": round(steps / seconds, 1),
            "episodes_per_min": round(60 * args.episodes / seconds, 1),
            "same_records_as_first": dicts == first,
        }
        result["rows"].append(row)
        print(json.dumps(row), flush=True)
    report(result, args.json)


if __name__ == "__main__":
    main()
