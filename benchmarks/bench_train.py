"""Training throughput against the compute roofline of the networks (docs/BENCHMARKS.md).

    python benchmarks/bench_train.py [--updates 4] [--json FILE]

For concat and crfn at 128x128 depth + the replica-like spectrogram:
* FLOPs per frame, counted by torch's FlopCounterMode: one rollout forward, plus one forward and
  backward per PPO epoch (SoundSpaces: 4 epochs);
* the machine's fp32 matmul GFLOP/s (torch, all cores) -> roofline frames/s = GFLOP/s / FLOPs;
* network-only frames/s: the rollout's forward passes and the PPO update on recorded-size fake
  observations (no simulator), in fp32 and with bf16 autocast;
* end-to-end frames/s of ``trainer.train`` on replica-like (simulator included, its caches
  cold as in a fresh run), for the SoundSpaces configuration and the ``*-quick`` one, after a
  warm-up update.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import torch
from machine import describe
from torch.utils.flop_counter import FlopCounterMode

SHAPES = {"depth": (128, 128, 1), "spectrogram": (65, 69, 2)}


def matmul_gflops(n: int = 2048, repeat: int = 8) -> float:
    a, b = torch.rand(n, n), torch.rand(n, n)
    for _ in range(2):
        a @ b
    t = time.perf_counter()
    for _ in range(repeat):
        a @ b
    return 2 * n**3 * repeat / (time.perf_counter() - t) / 1e9


def conv_layer_rates(batch: int = 512) -> dict[str, dict[str, float]]:
    """GFLOP/s of each conv layer of the two encoders, forward and backward, channels-last."""
    from trainer.models.policy import AudioNavPolicy

    policy = AudioNavPolicy(SHAPES, "concat").to(memory_format=torch.channels_last)
    x = {k: torch.rand(batch, *s).permute(0, 3, 1, 2) for k, s in SHAPES.items()}
    rates = {}
    for name, key, cnn in (
        ("visual", "depth", policy.visual_encoder.cnn),
        ("audio", "spectrogram", policy.audio_encoder.cnn),
    ):
        h = x[key].contiguous(memory_format=torch.channels_last)
        for i, conv in enumerate(m for m in cnn if isinstance(m, torch.nn.Conv2d)):
            inp = h.detach().requires_grad_(i > 0)  # the first layer needs no input gradient
            out = conv(inp)
            grad = torch.randn_like(out)
            macs = out.numel() * conv.in_channels * conv.kernel_size[0] * conv.kernel_size[1]
            wanted = [conv.weight] + ([inp] if i > 0 else [])
            fwd = min(_timed(lambda c=conv, v=inp: c(v)) for _ in range(3))
            both = min(
                _timed(lambda c=conv, v=inp, w=wanted, g=grad: torch.autograd.grad(c(v), w, g))
                for _ in range(3)
            )
            rates[f"{name}{i + 1}"] = {
                "fwd_gflops": 2 * macs / fwd / 1e9,
                "bwd_gflops": 2 * macs * len(wanted) / (both - fwd) / 1e9,
            }
            h = torch.relu(out.detach())
    return rates


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def fake_obs(n: int) -> dict[str, torch.Tensor]:
    return {k: torch.rand(n, *s) for k, s in SHAPES.items()}


def flops_per_frame(policy, epochs: int) -> dict[str, float]:
    n, t_len = 8, 16
    with FlopCounterMode(display=False) as counter:
        with torch.no_grad():
            policy.act(fake_obs(n), torch.zeros(n, 512), torch.ones(n, 1))
    act = counter.get_total_flops() / n
    masks = torch.ones(t_len, n // 2, 1)
    with FlopCounterMode(display=False) as counter:
        values, logp, ent = policy.evaluate_actions(
            fake_obs(t_len * n // 2),
            torch.zeros(n // 2, 512),
            masks,
            torch.zeros(t_len * n // 2, dtype=torch.long),
        )
        (values.sum() + logp.sum() + ent.sum()).backward()
    train = counter.get_total_flops() / (t_len * n // 2)
    return {"act": act, "fwd_bwd": train, "per_frame": act + epochs * train}


def network_fps(policy, envs: int, steps: int, epochs: int, minibatches: int, bf16: bool) -> float:
    """Frames/s of rollout forwards + PPO update, on fake observations (no simulator)."""
    from trainer.ppo import RolloutStorage, ppo_update

    storage = RolloutStorage(steps, envs, SHAPES, dict.fromkeys(SHAPES, torch.float32), 512, "cpu")
    for v in storage.obs.values():
        v.uniform_()
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-5)
    autocast = torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16)
    t = time.perf_counter()
    with torch.no_grad(), autocast:
        for s in range(steps):
            policy.act(
                {k: v[s] for k, v in storage.obs.items()}, storage.hidden[s], storage.masks[s]
            )
    storage.returns.normal_()
    ppo_update(policy, optimizer, storage, 0.1, epochs, minibatches, 0.5, 0.2, 0.5, bf16)
    return envs * steps / (time.perf_counter() - t)


def end_to_end_fps(preset: str, fusion: str, updates: int) -> dict[str, float]:
    from trainer.presets import preset_config
    from trainer.tracking import JsonlSink
    from trainer.train import train

    config = preset_config(
        preset,
        fusion=fusion,
        num_updates=updates + 1,
        eval_episodes=1,
        eval_interval=0,
        checkpoint_interval=10_000,
    )
    fps: list[float] = []
    out = tempfile.mkdtemp(prefix="avnav-bench-train-")
    train(config, out, JsonlSink(out), on_update=lambda u, v: fps.append(v["perf/fps"]))
    return {"first_update_fps": fps[0], "fps": sum(fps[1 : updates + 1]) / updates}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--updates", type=int, default=3, help="measured end-to-end updates")
    parser.add_argument("--json", help="also write the results to this file")
    parser.add_argument("--skip-e2e", action="store_true")
    args = parser.parse_args()
    os.environ.setdefault("AVNAV_CACHE", tempfile.mkdtemp(prefix="avnav-bench-cache-"))
    from trainer.models.policy import AudioNavPolicy
    from trainer.presets import QUICK

    results: dict = {"machine": describe(), "threads": torch.get_num_threads(),
                     "matmul_gflops": matmul_gflops()}  # fmt: skip
    print(f"torch threads {results['threads']}, fp32 matmul {results['matmul_gflops']:.1f} GFLOP/s")
    results["conv_layers"] = conv_layer_rates()
    for name, r in results["conv_layers"].items():
        print(f"  {name}: forward {r['fwd_gflops']:.1f}, backward {r['bwd_gflops']:.1f} GFLOP/s")
    for fusion in ("concat", "crfn"):
        policy = AudioNavPolicy(SHAPES, fusion).to(memory_format=torch.channels_last)
        quick = tuple(
            QUICK[k] for k in ("num_envs", "rollout_steps", "ppo_epochs", "num_mini_batch")
        )
        for name, (envs, steps, epochs, minibatches) in {
            "soundspaces": (5, 150, 4, 1),
            "quick": quick,
        }.items():
            flops = flops_per_frame(policy, epochs)
            roofline = results["matmul_gflops"] * 1e9 / flops["per_frame"]
            row = {
                "gflop_per_frame": flops["per_frame"] / 1e9,
                "roofline_fps": roofline,
                "network_fps_fp32": network_fps(policy, envs, steps, epochs, minibatches, False),
                # bf16 is several times slower on CPUs without AMX: a quarter of the rollout
                # gives the same rate in a quarter of the time.
                "network_fps_bf16": network_fps(
                    policy, envs, max(16, steps // 4), epochs, minibatches, True
                ),
            }
            if not args.skip_e2e:
                preset = (
                    "replica-depth-concat"
                    if name == "soundspaces"
                    else "replica-depth-concat-quick"
                )
                row.update(end_to_end_fps(preset, fusion, args.updates))
            results[f"{fusion}/{name}"] = row
            print(f"{fusion:>7} {name:>11}: " + ", ".join(f"{k} {v:,.2f}" for k, v in row.items()))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
