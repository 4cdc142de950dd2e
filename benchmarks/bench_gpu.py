"""Frames/s of the paper network on one device at 16-512 envs (run it through bench_gpu.sh).

    python benchmarks/bench_gpu.py [--device cuda] [--envs 16 32 64 128 256 512] [--dry-run]

Figures per env count, all in the precision a run would pick there (``precision=auto``:
bf16 autocast on CUDA and on CPUs with AMX / AVX-512 BF16, fp32 elsewhere):

* ``network``: SoundSpaces' PPO shape (150-step rollouts, 4 epochs, 1 mini-batch) on
  recorded-size observations already on the device: the rollout's forward passes plus the PPO
  update, i.e. the ceiling the trainer can reach there;
* ``compiled`` (``--compile``): the same with the encoders under ``torch.compile`` (CUDA
  graphs on CUDA), whose shapes are fixed (the rollout's batch, the PPO mini-batch);
* ``end to end`` (``--e2e-envs``, default 64-512): ``trainer.train`` on replica-like at that
  many envs, simulator included on this machine's CPU cores (first visits on every core,
  sim_pool.py), mean ``perf/fps`` after a warm-up update, heard on warm observations (a first
  pass of the same run, or a prewarmed store with ``--prewarmed``) and unheard cold, each with
  the share of its wall time spent waiting on the simulator (``system/sim_wait_share``).

The goals (issues 15, 41): >= 8,300 frames/s on one H100 heard, i.e. 30 M frames, a paper-scale
Replica run, in under an hour; unheard within 2x of heard. ``--dry-run`` shrinks every shape
so the whole script runs in seconds (the test suite runs it on CPU to keep it working).
Results go to docs/BENCHMARKS.md.
"""

from __future__ import annotations

import argparse
import copy
import os
import tempfile

import torch
from bench_train import SHAPES, network_fps
from machine import describe, save
from scratch import scratch_folder


def end_to_end(device: str, envs: int, steps: int, updates: int, sounds: str) -> dict:
    """``trainer.train`` on replica-like: mean frames/s and the share of the wall time spent
    stepping the simulator (``system/sim_wait_share``) over the updates after the first."""
    from trainer.presets import preset_config
    from trainer.tracking import JsonlSink
    from trainer.train import train

    config = preset_config(
        "replica-depth-crfn",
        device=device,
        precision="auto",  # as the network rows: bf16 where the device has it
        sounds=sounds,
        num_envs=envs,
        rollout_steps=steps,
        num_updates=updates + 1,
        eval_interval=0,
        eval_episodes=1,
        test_episodes=0,
        checkpoint_interval=10**6,
    )
    fps: list[float] = []
    share: list[float] = []

    def seen(update: int, values: dict) -> None:
        if update > 1:  # the first update pays the process's start: CUDA, scenes, FFT plans
            fps.append(values["perf/fps"])
            if "system/sim_wait_share" in values:
                share.append(values["system/sim_wait_share"])

    with tempfile.TemporaryDirectory(prefix="avnav-bench-gpu-") as out:  # ~75 MB a run
        train(config, out, JsonlSink(out), on_update=seen)
    return {
        "fps": sum(fps) / len(fps),
        "sim_share": sum(share) / len(share) if share else None,
    }


def end_to_end_rows(
    device: str, envs: int, steps: int, updates: int, prewarmed: bool, audio_both: bool = False
) -> dict:
    """Heard on warm observations, unheard cold (issue 41, part 4).

    Heard: on a store ``avnav sim prewarm --spectrograms`` filled ($AVNAV_CACHE, with
    ``--prewarmed``), else on the observations a first pass of the same run left in this
    process's caches (the same seed replays the same episodes; what a prewarmed store serves,
    read from memory). Unheard: cold, as every unheard run is (73 training sounds per goal
    cannot be prewarmed in full). ``audio_both``: unheard once more with the sound's part of
    first visits on the CPU ($AVNAV_SIM_AUDIO_DEVICE=cpu) instead of the GPU."""
    row = {}
    if not prewarmed:
        end_to_end(device, envs, steps, updates, "heard")  # fills the caches
    heard = end_to_end(device, envs, steps, updates, "heard")
    row["heard_fps"], row["heard_sim_share"] = heard["fps"], heard["sim_share"]
    from trainer.sim import observations

    observations._SHARED.clear()  # nothing of the heard runs helps the unheard one
    unheard = end_to_end(device, envs, steps, updates, "unheard")
    row["unheard_fps"], row["unheard_sim_share"] = unheard["fps"], unheard["sim_share"]
    row["unheard_over_heard"] = unheard["fps"] / heard["fps"]
    if audio_both and device.startswith("cuda"):  # the sound's part on the CPU, to compare
        observations._SHARED.clear()
        os.environ["AVNAV_SIM_AUDIO_DEVICE"] = "cpu"
        try:
            cpu = end_to_end(device, envs, steps, updates, "unheard")
        finally:
            del os.environ["AVNAV_SIM_AUDIO_DEVICE"]
        row["unheard_cpu_audio_fps"], row["unheard_cpu_audio_sim_share"] = (
            cpu["fps"],
            cpu["sim_share"],
        )
    return row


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
        default=[64, 128, 256, 512],
        help="env counts to also train end to end (simulator included), heard and unheard",
    )
    parser.add_argument(
        "--prewarmed",
        action="store_true",
        help="$AVNAV_CACHE holds a store `avnav sim prewarm --splits train --sounds heard "
        "--spectrograms` filled: heard rows read it instead of warming caches first",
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
    parser.add_argument(
        "--audio-both",
        action="store_true",
        help="also train unheard with the sound's part on the CPU (to compare with the GPU)",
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
        if "AVNAV_CACHE" not in os.environ:
            os.environ["AVNAV_CACHE"] = str(scratch_folder("avnav-bench-gpu-cache-"))
    # A system sample (with the simulator's share) every update of the end-to-end rows.
    # (75 us a sample: 0.15 % of a core at this rate; updates take longer than 0.05 s.)
    os.environ.setdefault("AVNAV_SYSTEM_INTERVAL", "0.05")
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
            row |= end_to_end_rows(
                str(device), envs, e2e_steps, updates, args.prewarmed, args.audio_both
            )
        results["rows"].append(row)
        extra = "".join(
            f", {label} {row[k]:,.0f}"
            for k, label in (
                ("compiled_network_fps", "compiled"),
                ("heard_fps", "end to end heard"),
                ("unheard_fps", "unheard"),
                ("unheard_cpu_audio_fps", "unheard, sound on the CPU"),
            )
            if k in row
        )
        shares = "".join(
            f", simulator {row[k]:.0%} of {label}"
            for k, label in (("heard_sim_share", "heard"), ("unheard_sim_share", "unheard"))
            if row.get(k) is not None
        )
        print(
            f"{envs:>4} envs: network {row['network_fps']:,.0f} frames/s{extra}{shares}", flush=True
        )
        save(results, args.json)  # after every row: a run cut short keeps what it measured


if __name__ == "__main__":
    main()
