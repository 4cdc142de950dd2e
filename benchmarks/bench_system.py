"""The cost of a run's system metrics (trainer/system_metrics.py) to training (docs/BENCHMARKS.md,
"System metrics"). Goal: under 1 % of training frames/s.

    python benchmarks/bench_system.py [--reps 3] [--updates 6] [--interval 5] [--json FILE]

* Per sample: the median wall time of ``SystemSampler.sample()`` (psutil's reads of /proc, the
  load average, two disk-free calls; NVML's three per GPU where there is one), and what it costs
  a training process at the sampling interval: us per sample x samples per second, as a share
  of one core (the sample holds the GIL, so the training thread waits for it at most that
  long). Plus the two clock reads per env.step that time the simulator's share.
* A/B: end-to-end training frames/s (``trainer.train`` on the tiny dataset, the mean of
  perf/fps over the updates after the first) with sampling on (``--interval``) and off
  (AVNAV_SYSTEM_INTERVAL=0), alternated on, off, on, off, ... ``--reps`` times each, after
  one warm-up run that fills the caches. Pause other work on the machine first.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time

from machine import describe, report
from scratch import scratch_folder


def per_sample_us(samples: int = 2000) -> dict[str, float]:
    from trainer.sim import spectrum_store
    from trainer.system_metrics import SystemSampler

    folder = scratch_folder("avnav-bench-system-")
    folders = {"system/disk_free_gb": folder, "system/spectra_disk_free_gb": spectrum_store.root()}
    sampler = SystemSampler(5.0, folders, gpus=True)  # not started: sampled here, timed
    for _ in range(50):
        sampler.sample()
    times = []
    for _ in range(samples):
        t = time.perf_counter()
        sampler.sample()
        times.append(time.perf_counter() - t)
    t = time.perf_counter()
    for _ in range(100_000):
        time.perf_counter()
    clock_us = (time.perf_counter() - t) / 100_000 * 1e6
    return {
        "sample_us_median": statistics.median(times) * 1e6,
        "sample_us_p99": sorted(times)[int(0.99 * len(times))] * 1e6,
        "gpus_sampled": len(sampler.gpus.handles) if sampler.gpus else 0,
        "clock_read_us": clock_us,
    }


def train_fps(updates: int, interval: float) -> float:
    from trainer.presets import preset_config
    from trainer.tracking import JsonlSink
    from trainer.train import train

    os.environ["AVNAV_SYSTEM_INTERVAL"] = str(interval)
    config = preset_config(
        "smoke",
        num_envs=2,
        rollout_steps=16,
        num_updates=updates + 1,
        eval_episodes=1,
        test_episodes=0,
        eval_interval=0,
        checkpoint_interval=10_000,
        train_episode_log_interval=10_000,
    )
    logged: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="avnav-bench-system-") as out:  # its checkpoints
        train(config, out, JsonlSink(out), on_update=lambda u, v: logged.append(dict(v)))
    measured = logged[1 : updates + 1]  # the first update builds scenes
    fps = sum(v["perf/fps"] for v in measured) / len(measured)
    samples = sum("system/rss_mb" in v for v in logged)
    print(f"sampling {'off' if not interval else f'every {interval} s'}: {fps:.2f} frames/s "
          f"({samples} samples logged)", file=sys.stderr, flush=True)  # fmt: skip
    return fps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--reps", type=int, default=3, help="runs with sampling on, and off")
    parser.add_argument("--updates", type=int, default=6, help="measured updates a run")
    parser.add_argument("--interval", type=float, default=5.0, help="seconds between samples")
    parser.add_argument("--json", help="also write the result here")
    args = parser.parse_args()

    cost = per_sample_us()
    share = cost["sample_us_median"] / 1e6 / args.interval  # of one core's (the GIL's) time
    train_fps(2, 0)  # warm-up: the tiny scenes' caches
    on, off = [], []
    for _ in range(args.reps):
        on.append(train_fps(args.updates, args.interval))
        off.append(train_fps(args.updates, 0))
    change = statistics.mean(on) / statistics.mean(off) - 1
    report(
        {
            "machine": describe(),
            "interval_s": args.interval,
            **cost,
            "sampling_share_of_one_core": share,
            "fps_on": on,
            "fps_off": off,
            "fps_change": change,
            "fps_spread_off": (max(off) - min(off)) / statistics.mean(off),
        },
        args.json,
    )


if __name__ == "__main__":
    main()
