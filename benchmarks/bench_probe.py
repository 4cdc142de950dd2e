"""The audio probe's time: its env without spectrograms against one that computes them.

    python benchmarks/bench_probe.py --checkpoint RUN/checkpoints/best.pt [--episodes 16]

With audio blanked the blanker replaces every spectrogram, so the probe's env runs without
audio (trainer/evaluate.py). This plays the first ``--episodes`` test episodes of the
checkpoint's split with audio blanked both ways, with the spectrogram store off
(``AVNAV_SPECTRA_GB=0``: every first visit computed, as for a new policy's paths), the way that
computes them first, and checks that both give the same records.
"""

from __future__ import annotations

import argparse
import json
import os
import time

from machine import describe, report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--json")
    args = parser.parse_args()
    os.environ["AVNAV_SPECTRA_GB"] = "0"
    import trainer.evaluate as evaluation
    from trainer.checkpoint import load_policy

    config, policy, _ = load_policy(args.checkpoint)
    skipping = evaluation._env

    def hearing(config, split, sounds, num_envs, audio=None):  # as before: always the config's
        return skipping(config, split, sounds, num_envs)

    result: dict = {"machine": describe(), "checkpoint": args.checkpoint,
                    "episodes": args.episodes}  # fmt: skip
    records = {}
    for name, make in (("computing spectrograms", hearing), ("without them", skipping)):
        evaluation._env = make
        t = time.perf_counter()
        _, recs = evaluation.evaluate(
            policy, config, "test", num_episodes=args.episodes, blank="audio", draws=1
        )
        result[name] = {"seconds": time.perf_counter() - t,
                        "steps": sum(len(r.trajectory) for r in recs)}  # fmt: skip
        records[name] = [r.to_dict() for r in recs]
        print(name, json.dumps(result[name]), flush=True)
    result["same_records"] = records["computing spectrograms"] == records["without them"]
    report(result, args.json)


if __name__ == "__main__":
    main()
