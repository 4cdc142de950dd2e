"""Training throughput against the compute roofline of the networks (docs/BENCHMARKS.md).

    python benchmarks/bench_train.py [--updates 4] [--json FILE]

For concat and crfn at 128x128 depth + the replica-like spectrogram:
* FLOPs per frame, counted by torch's FlopCounterMode: one rollout forward, plus one forward and
  backward per PPO epoch (SoundSpaces: 4 epochs);
* the machine's fp32 matmul GFLOP/s (torch, all cores) -> roofline frames/s = GFLOP/s / FLOPs;
* network-only frames/s (the second of two passes): the rollout's forward passes and the PPO
  update on recorded-size fake observations (no simulator), in fp32 and with bf16 autocast;
* end-to-end frames/s of ``trainer.train`` on replica-like (simulator included), for the
  SoundSpaces configuration and the ``*-quick`` one, after a warm-up update, in the precision
  the run picks (``precision=auto``). Its caches are cold as in a fresh run on a new machine,
  unless ``$AVNAV_CACHE`` names a cache (e.g. one filled by ``avnav sim prewarm
  --spectrograms``: a fresh process on a prewarmed cache).
"""

from __future__ import annotations

import argparse
import os
import time

import torch
from machine import describe, save
from scratch import scratch_folder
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


def space_to_depth_conv(x_nhwc: torch.Tensor, conv: torch.nn.Conv2d) -> torch.Tensor:
    """``conv`` (kernel k = a multiple of its stride s) as a k/s conv over s x s blocks moved to
    channels: the same function (the layout issue 15 asked to try for the first visual conv)."""
    n, h, w, c = x_nhwc.shape
    k, s = conv.kernel_size[0], conv.stride[0]
    hh, ww = (h - k) // s * s + k, (w - k) // s * s + k
    x = x_nhwc[:, :hh, :ww].reshape(n, hh // s, s, ww // s, s, c)
    x = x.permute(0, 1, 3, 5, 2, 4).reshape(n, hh // s, ww // s, c * s * s).permute(0, 3, 1, 2)
    o, kb = conv.out_channels, k // s
    weight = conv.weight.view(o, c, kb, s, kb, s).permute(0, 1, 3, 5, 2, 4)
    return torch.nn.functional.conv2d(x, weight.reshape(o, c * s * s, kb, kb), conv.bias)


def first_conv_layouts(batch: int = 512) -> dict[str, dict[str, float]]:
    """Milliseconds of the visual CNN's first conv (forward, forward + weight gradient), as
    it is, as space-to-depth, and the whole visual CNN in blocks of 128 samples (its
    activations then stay in the caches), fp32 and bf16; with the largest difference from
    the direct conv's output."""
    from trainer.models.encoders import VisualCNN

    cnn = VisualCNN(True, False).to(memory_format=torch.channels_last).cnn
    conv = cnn[0]
    x = torch.rand(batch, 128, 128, 1)
    nchw = x.permute(0, 3, 1, 2)
    direct = conv(nchw)
    ways = {
        "conv1 direct": lambda: conv(nchw),
        "conv1 space-to-depth": lambda: space_to_depth_conv(x, conv),
        "visual CNN whole": lambda: cnn(nchw),
        "visual CNN in blocks of 128": lambda: torch.cat([cnn(p) for p in nchw.split(128)]),
    }
    out = {}
    for bf16 in (False, True):
        for name, fn in ways.items():
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                fwd = min(_timed(fn) for _ in range(3))
                both = min(
                    _timed(lambda f=fn: torch.autograd.grad(f().float().sum(), [conv.weight]))
                    for _ in range(3)
                )
                with torch.no_grad():
                    err = float((fn().float() - direct).abs().max()) if "conv1" in name else 0.0
            out[f"{name} ({'bf16' if bf16 else 'fp32'})"] = {
                "fwd_ms": fwd * 1e3, "fwd_bwd_ms": both * 1e3, "max_diff": err}  # fmt: skip
    return out


def _nn_gru_rollout(gru, x, h, masks):
    """``torch.nn.GRU`` over a rollout, split where an episode starts (the model's GRU until
    2026-12-15): the reference ``trainer.models.gru.gru_sequence`` replaced."""
    bounds = [0, *((masks[1:, :, 0] == 0).any(dim=1).nonzero().flatten().add(1).tolist()),
              x.shape[0]]  # fmt: skip
    outs, h = [], h.unsqueeze(0)
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        out, h = gru(x[a:b], h * masks[a].view(1, -1, 1))
        outs.append(out)
    return torch.cat(outs), h.squeeze(0)


def recurrence_and_optimiser() -> dict[str, dict[str, float]]:
    """Milliseconds (best of 3) of the GRU's forward + backward over a PPO mini-batch (64
    steps, 1 episode start in 50 steps) as torch.nn.GRU and as gru_sequence, and of one Adam
    step over the concat policy's parameters, for-loop and fused."""
    from trainer.models.gru import gru_sequence
    from trainer.models.policy import AudioNavPolicy
    from trainer.ppo import make_optimizer

    rows: dict[str, dict[str, float]] = {}
    gru = torch.nn.GRU(1024, 512)
    for envs in (2, 8):
        x = torch.randn(64, envs, 1024, requires_grad=True)
        h, masks = torch.zeros(envs, 512), (torch.rand(64, envs, 1) > 0.02).float()
        row = {}
        for name, fn in (("nn_gru_ms", _nn_gru_rollout), ("gru_sequence_ms", gru_sequence)):

            def once(fn=fn, x=x, h=h, masks=masks):
                out, last = fn(gru, x, h, masks)
                (out.sum() + last.sum()).backward()

            row[name] = 1e3 * min(_timed(once) for _ in range(3))
        rows[f"GRU 64 steps x {envs} envs"] = row
    policy = AudioNavPolicy(SHAPES, "concat")
    for p in policy.parameters():
        p.grad = torch.randn_like(p) * 1e-3
    loop = torch.optim.Adam(policy.parameters(), lr=1e-5, eps=1e-5)
    fused = make_optimizer(policy, 1e-5, 1e-5)
    rows["Adam step, 4.3 M parameters"] = {
        "for_loop_ms": 1e3 * min(_timed(loop.step) for _ in range(5)),
        "fused_ms": 1e3 * min(_timed(fused.step) for _ in range(5)),
    }
    return rows


def update_with_each_gru(bf16_too: bool) -> dict[str, dict[str, float]]:
    """Seconds (best of 4, the two alternated) of one PPO update of the concat policy on fake
    rollouts (16 envs x 64 steps, 1 episode start in 50 steps) with the model's GRU and with
    torch.nn.GRU in its place, in the quick preset's shape and in the 1-epoch x 8 one."""
    from trainer.models.policy import AudioNavPolicy, RecurrentEncoder
    from trainer.ppo import ppo_update

    policy = AudioNavPolicy(SHAPES, "concat").to(memory_format=torch.channels_last)
    model_gru = RecurrentEncoder.sequence

    def nn_gru(self, x, h, masks):
        return _nn_gru_rollout(self.gru, x, h, masks)

    rows = {}
    for epochs, minibatches in ((4, 2), (1, 8)):
        for bf16 in (False, True) if bf16_too else (False,):
            storage, optimizer = fake_rollout(policy, 16, 64, "cpu")
            storage.masks.copy_((torch.rand_like(storage.masks) > 0.02).float())
            args = (policy, optimizer, storage, 0.1, epochs, minibatches, 0.5, 0.2, 0.5, bf16)
            best = {"nn_gru_s": float("inf"), "gru_sequence_s": float("inf")}
            try:
                for _ in range(4):
                    for name, sequence in (("nn_gru_s", nn_gru), ("gru_sequence_s", model_gru)):
                        RecurrentEncoder.sequence = sequence
                        best[name] = min(best[name], _timed(lambda a=args: ppo_update(*a)))
            finally:
                RecurrentEncoder.sequence = model_gru
            label = f"PPO update, {epochs} epochs x {minibatches} mini-batches"
            rows[f"{label} ({'bf16' if bf16 else 'fp32'})"] = best
    return rows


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


def fake_rollout(policy, envs: int, steps: int, device):
    """A rollout of random observations and returns on ``device``, and an optimiser for
    ``policy``: what the PPO update needs, without a simulator."""
    from trainer.ppo import RolloutStorage, make_optimizer

    storage = RolloutStorage(steps, envs, SHAPES, dict.fromkeys(SHAPES, torch.float32), 512, device)
    for v in storage.obs.values():
        v.uniform_()
    storage.returns.normal_()
    return storage, make_optimizer(policy, 1e-5, 1e-5)


def network_fps(
    policy, envs: int, steps: int, epochs: int, minibatches: int, bf16: bool,
    device: str | torch.device = "cpu", warmup: bool = False,
) -> float:  # fmt: skip
    """Frames/s of rollout forwards + PPO update, on fake observations on ``device`` (no
    simulator); ``warmup``: time a second pass (kernels chosen, memory pools grown)."""
    from trainer.ppo import bf16_autocast, ppo_update

    device = torch.device(device)
    storage, optimizer = fake_rollout(policy, envs, steps, device)

    def once() -> float:
        sync(device)
        t = time.perf_counter()
        with torch.inference_mode(), bf16_autocast(policy, bf16):
            for s in range(steps):
                obs = {k: v[s] for k, v in storage.obs.items()}
                policy.act(obs, storage.hidden[s], storage.masks[s])
        ppo_update(policy, optimizer, storage, 0.1, epochs, minibatches, 0.5, 0.2, 0.5, bf16)
        sync(device)
        return envs * steps / (time.perf_counter() - t)

    if warmup:
        once()
    return once()


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def overlap(policy, envs: int, steps: int, epochs: int, minibatches: int, bf16: bool) -> dict:
    """Would computing first visits during the PPO update pay? Seconds of one update alone,
    of as many first-visit spectrograms as a quick rollout meets (~63 % of its frames, the
    trained policy's rate) on the simulator's threads alone, and of both at once."""
    import threading

    from trainer.ppo import ppo_update
    from trainer.sim.env import AudioGoalCore
    from trainer.sim.observations import compute_missing

    storage, optimizer = fake_rollout(policy, envs, steps, "cpu")
    core = AudioGoalCore(dataset="replica-like", split="val", visual="none")
    goals = iter(range(10**6))

    def update() -> None:
        ppo_update(policy, optimizer, storage, 0.1, epochs, minibatches, 0.5, 0.2, 0.5, bf16)

    def first_visits() -> None:  # fresh (goal, node, heading)s, never stored to disk
        scene = core.scene_ids[0]
        nodes = core.dataset.scene(scene).graph.num_nodes
        table = core.audio_table(scene, next(goals) % nodes, core.sound_names[0])
        count = int(0.63 * envs * steps)
        jobs = [(table, i // 4 % nodes, i % 4) for i in range(count)]
        for i in range(0, count, envs):  # one vector-env step's misses at a time
            compute_missing(jobs[i : i + envs])

    update(), first_visits()  # warm-up
    alone = {"update_s": _timed(update), "first_visits_s": _timed(first_visits)}

    def both() -> None:
        thread = threading.Thread(target=first_visits)
        thread.start()
        update()
        thread.join()

    alone["both_s"] = _timed(both)
    alone["gain"] = (alone["update_s"] + alone["first_visits_s"]) / alone["both_s"]
    return alone


def end_to_end_fps(
    preset: str, fusion: str, updates: int, precision: str | None = None
) -> dict[str, float]:
    from trainer.presets import preset_config
    from trainer.tracking import JsonlSink
    from trainer.train import train

    overrides = {"precision": precision} if precision else {}
    config = preset_config(
        preset,
        fusion=fusion,
        num_updates=updates + 1,
        eval_episodes=1,
        eval_interval=0,
        checkpoint_interval=10_000,
        **overrides,
    )
    logged: list[dict] = []
    out = scratch_folder("avnav-bench-train-")
    train(config, out, JsonlSink(out), on_update=lambda u, v: logged.append(dict(v)))
    from trainer.hardware import resolve_precision

    def mean(key: str) -> float:  # over the measured updates (the first one warms up)
        return sum(v[key] for v in logged[1 : updates + 1]) / updates

    return {
        "first_update_fps": logged[0]["perf/fps"],
        "fps": mean("perf/fps"),
        # Where an update's wall time goes: the rollout (simulator + forwards) and PPO.
        "rollout_s": mean("perf/rollout_seconds"),
        "update_s": mean("perf/update_seconds"),
        "precision": resolve_precision(config.precision, torch.device("cpu")),
    }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--updates", type=int, default=3, help="measured end-to-end updates")
    parser.add_argument("--json", help="also write the results to this file")
    parser.add_argument("--skip-e2e", action="store_true")
    parser.add_argument("--skip-layers", action="store_true", help="no per-layer rows")
    parser.add_argument("--fusions", nargs="+", default=["concat", "crfn"])
    parser.add_argument("--shapes", nargs="+", default=["soundspaces", "quick"],
                        choices=["soundspaces", "quick"])  # fmt: skip
    parser.add_argument(
        "--overlap", action="store_true", help="only measure first visits during the update"
    )
    parser.add_argument(
        "--precision",
        choices=["auto", "fp32", "bf16"],
        help="end to end in this precision (default: the preset's, auto)",
    )
    args = parser.parse_args()
    if "AVNAV_CACHE" not in os.environ:
        os.environ["AVNAV_CACHE"] = str(scratch_folder("avnav-bench-cache-"))
    if args.overlap:
        os.environ["AVNAV_SPECTRA_GB"] = "0"  # first visits must be computed, not read
        from trainer.hardware import resolve_precision
        from trainer.models.policy import AudioNavPolicy
        from trainer.presets import preset_config

        c = preset_config("replica-depth-concat-quick")
        bf16 = resolve_precision(c.precision, torch.device("cpu")) == "bf16"
        policy = AudioNavPolicy(SHAPES, "concat").to(memory_format=torch.channels_last)
        for epochs in sorted({c.ppo_epochs, 4}):
            r = overlap(policy, c.num_envs, c.rollout_steps, epochs, c.num_mini_batch, bf16)
            label = f"{epochs} PPO epochs ({'bf16' if bf16 else 'fp32'})"
            print(f"{label}: update {r['update_s']:.2f} s, "
                  f"first visits {r['first_visits_s']:.2f} s, both at once {r['both_s']:.2f} s: "
                  f"overlap gains {r['gain']:.2f}x")  # fmt: skip
        return
    from trainer.models.policy import AudioNavPolicy
    from trainer.presets import preset_config

    results: dict = {"machine": describe(), "threads": torch.get_num_threads(),
                     "matmul_gflops": matmul_gflops()}  # fmt: skip
    print(f"torch threads {results['threads']}, fp32 matmul {results['matmul_gflops']:.1f} GFLOP/s")
    if not args.skip_layers:
        results["conv_layers"] = conv_layer_rates()
        for name, r in results["conv_layers"].items():
            print(
                f"  {name}: forward {r['fwd_gflops']:.1f}, backward {r['bwd_gflops']:.1f} GFLOP/s"
            )
        results["first_conv_layouts"] = first_conv_layouts()
        for name, r in results["first_conv_layouts"].items():
            print(f"  {name}: forward {r['fwd_ms']:.1f} ms, forward + weight gradient "
                  f"{r['fwd_bwd_ms']:.1f} ms (max diff {r['max_diff']:.1e})")  # fmt: skip
        results["recurrence_and_optimiser"] = recurrence_and_optimiser()
        from trainer.hardware import native_bf16

        bf16_too = native_bf16(torch.device("cpu"))
        results["recurrence_and_optimiser"].update(update_with_each_gru(bf16_too))
        for name, r in results["recurrence_and_optimiser"].items():
            print(f"  {name}: " + ", ".join(f"{k} {v:.3g}" for k, v in r.items()))
    q = preset_config("replica-depth-concat-quick")
    shapes = {"soundspaces": (5, 150, 4, 1),
              "quick": (q.num_envs, q.rollout_steps, q.ppo_epochs, q.num_mini_batch)}  # fmt: skip
    for fusion in args.fusions:
        policy = AudioNavPolicy(SHAPES, fusion).to(memory_format=torch.channels_last)
        for name in args.shapes:
            envs, steps, epochs, minibatches = shapes[name]
            flops = flops_per_frame(policy, epochs)
            roofline = results["matmul_gflops"] * 1e9 / flops["per_frame"]
            row = {
                "gflop_per_frame": flops["per_frame"] / 1e9,
                "roofline_fps": roofline,
                # The second of two passes: the first picks oneDNN's kernels (bf16 on AMX
                # most of all) and grows the allocator's pools.
                "network_fps_fp32": network_fps(
                    policy, envs, steps, epochs, minibatches, False, warmup=True
                ),
                # bf16 is several times slower on CPUs without AMX: a quarter of the rollout
                # gives the same rate in a quarter of the time.
                "network_fps_bf16": network_fps(
                    policy, envs, max(16, steps // 4), epochs, minibatches, True, warmup=True
                ),
            }
            if not args.skip_e2e:
                preset = (
                    "replica-depth-concat"
                    if name == "soundspaces"
                    else "replica-depth-concat-quick"
                )
                row.update(end_to_end_fps(preset, fusion, args.updates, args.precision))
            results[f"{fusion}/{name}"] = row
            shown = ", ".join(f"{k} {v:,.2f}" if isinstance(v, float) else f"{k} {v}"
                              for k, v in row.items())  # fmt: skip
            print(f"{fusion:>7} {name:>11}: {shown}")
    save(results, args.json)


if __name__ == "__main__":
    main()
