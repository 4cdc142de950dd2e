"""Frames/s of the paper network on one device at 16-512 envs (run it through bench_gpu.sh).

    python benchmarks/bench_gpu.py [--device cuda] [--envs 16 32 64 128 256 512] [--dry-run]

Figures per env count, all in the precision a run would pick there (``precision=auto``:
bf16 autocast on CUDA and on CPUs with AMX / AVX-512 BF16, fp32 elsewhere):

* ``network``: SoundSpaces' PPO shape (150-step rollouts, 4 epochs, 1 mini-batch) on
  recorded-size observations already on the device: the rollout's forward passes plus the PPO
  update, i.e. the ceiling the trainer can reach there;
* ``compiled`` (``--compile``): the same with the encoders under ``torch.compile`` (CUDA
  graphs on CUDA), whose shapes are fixed (the rollout's batch, the PPO mini-batch);
* ``end_to_end``: ``trainer.train`` on replica-like at that many envs (simulator included, on
  this machine's CPU cores), mean ``perf/fps`` after a warm-up update; only for ``--e2e-envs``.

The goal (issue 15): >= 8,300 frames/s on one H100, i.e. 30 M frames, a paper-scale Replica
run, in under an hour. ``--dry-run`` shrinks every shape so the whole script runs in seconds
(the test suite runs it on CPU to keep it working). Results go to docs/BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import copy
import os
import tempfile

import torch
from bench_train import SHAPES, network_fps
from machine import describe, save


def end_to_end_fps(device: str, envs: int, steps: int, updates: int) -> float:
    from trainer.presets import preset_config
    from trainer.tracking import JsonlSink
    from trainer.train import train

    config = preset_config(
        "replica-depth-crfn",
        device=device,
        precision="auto",  # as the network rows: bf16 where the device has it
        num_envs=envs,
        rollout_steps=steps,
        num_updates=updates + 1,
        eval_interval=0,
        eval_episodes=1,
        test_episodes=0,
        checkpoint_interval=10**6,
    )
    fps: list[float] = []
    out = tempfile.mkdtemp(prefix="avnav-bench-gpu-")
    train(config, out, JsonlSink(out), on_update=lambda u, v: fps.append(v["perf/fps"]))
    return sum(fps[1:]) / len(fps[1:])


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--envs", type=int, nargs="+", default=[16, 32, 64, 128, 256, 512])
    parser.add_argument(
        "--e2e-envs",
        type=int,
        nargs="*",
        default=[64, 256],
        help="env counts to also train end to end (simulator included)",
    )
    parser.add_argument("--fusion", default="crfn", choices=("crfn", "concat", "crfn-nofc"))
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="tiny shapes: check that the script works, measure nothing",
    )
    parser.add_argument(
        "--compile",
        action="store_true",
        help="also time the network with its encoders under torch.compile (fixed shapes; on "
        "CUDA with CUDA graphs)",
    )
    parser.add_argument("--json", help="also write the results to this file")
    args = parser.parse_args()
    from trainer.config import make_config
    from trainer.hardware import resolve_precision
    from trainer.models.policy import AudioNavPolicy
    from trainer.train import pick_device

    try:
        device = pick_device(make_config(device=args.device))
    except ValueError as exc:  # no CUDA here, or a device name that is not one
        raise SystemExit(f"bench_gpu: {exc}") from None
    precision = resolve_precision("auto", device)
    steps, epochs, e2e_steps, updates = (4, 1, 4, 1) if args.dry_run else (150, 4, 150, 2)
    if args.dry_run:
        os.environ.setdefault("AVNAV_CACHE", tempfile.mkdtemp(prefix="avnav-bench-gpu-cache-"))
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else describe()["cpu"]
    results: dict = {"machine": describe(), "device": name, "precision": precision, "rows": []}
    print(
        f"device {device} ({name}), precision {precision}, fusion {args.fusion}, "
        f"{steps}-step rollouts, {epochs} PPO epochs{' (dry run)' if args.dry_run else ''}"
    )
    policy = AudioNavPolicy(SHAPES, args.fusion).to(device, memory_format=torch.channels_last)
    compiled = None
    if args.compile:
        compiled = copy.deepcopy(policy)
        mode = "reduce-overhead" if device.type == "cuda" else None  # CUDA graphs
        for encoder in (compiled.visual_encoder, compiled.audio_encoder):
            encoder.compile(mode=mode, dynamic=False)
    for envs in args.envs:
        fps = network_fps(policy, envs, steps, epochs, 1, precision == "bf16", device, warmup=True)
        row = {"envs": envs, "network_fps": fps}
        if compiled is not None:
            row["compiled_network_fps"] = network_fps(
                compiled, envs, steps, epochs, 1, precision == "bf16", device, warmup=True
            )
        if envs in args.e2e_envs:
            row["end_to_end_fps"] = end_to_end_fps(str(device), envs, e2e_steps, updates)
        results["rows"].append(row)
        extra = "".join(
            f", {label} {row[k]:,.0f}"
            for k, label in (("compiled_network_fps", "compiled"), ("end_to_end_fps", "end to end"))
            if k in row
        )
        print(f"{envs:>4} envs: network {row['network_fps']:,.0f} frames/s{extra}", flush=True)
    save(results, args.json)


if __name__ == "__main__":
    main()
