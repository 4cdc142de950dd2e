"""Simulator throughput and first-visit costs (results go to docs/BENCHMARKS.md).

    python benchmarks/bench_sim.py [--agents 64] [--steps 300] [--json FILE]

Measures, on replica-like val episodes with depth + spectrogram observations:
env steps/s of the single env and of the vector env at 16 and 64 agents with warm caches (a
first pass fills them, the measured pass replays the same actions), the cold rate of that first
pass, first-visit costs (depth/RGB render, RIR, audio + spectrogram) at 44.1 and 16 kHz, scene
generation time, and cache memory per scene. Run it on an idle machine; it pins numerical
libraries and the simulator to one thread so "per core" means one core, then repeats the cold
pass with first visits computed on all cores ($AVNAV_SIM_THREADS).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "AVNAV_SIM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from machine import describe, save  # noqa: E402


def machine() -> dict:
    return describe() | {"numpy": np.__version__}


def timed(fn, repeat: int = 5) -> float:
    """Median seconds of ``repeat`` calls."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def vector_rates(agents: int, steps: int) -> dict:
    from trainer.sim.env import AudioGoalEnv, AudioGoalVectorEnv
    from trainer.sim.observations import shared_cache

    kwargs = dict(dataset="replica-like", split="val", visual="depth", audio=True)
    # Forward / left / right only: no episode ends within ``steps`` (< 500), so replaying the
    # same actions revisits exactly the same (node, heading, goal) keys.
    actions = np.random.default_rng(0).integers(1, 4, size=(steps, agents))
    env = AudioGoalVectorEnv(num_envs=agents, copy=False, **kwargs)
    out = {}
    env.reset(seed=0)
    t = time.perf_counter()
    for a in actions:
        env.step(a)
    out["cold_steps_per_s"] = agents * steps / (time.perf_counter() - t)
    cores = len(os.sched_getaffinity(0))
    if cores > 1:
        # The same cold pass with first visits computed on every core (scenes already loaded).
        from trainer.sim import observations

        os.environ["AVNAV_SIM_THREADS"] = str(min(4, cores))
        observations._SHARED.clear()
        env = AudioGoalVectorEnv(num_envs=agents, copy=False, **kwargs)
        env.reset(seed=0)
        t = time.perf_counter()
        for a in actions:
            env.step(a)
        out[f"cold_{min(4, cores)}_threads_steps_per_s"] = (
            agents * steps / (time.perf_counter() - t)
        )
        os.environ["AVNAV_SIM_THREADS"] = "1"
    for n in (agents, 16):
        # Envs of one process share their caches, so this one starts warm.
        env_n = env if n == agents else AudioGoalVectorEnv(num_envs=n, copy=False, **kwargs)
        env_n.reset(seed=0)
        t = time.perf_counter()
        for a in actions[:, :n]:
            env_n.step(a)
        out[f"warm_{n}_steps_per_s"] = n * steps / (time.perf_counter() - t)
    copying = AudioGoalVectorEnv(num_envs=agents, copy=True, **kwargs)
    copying.reset(seed=0)
    t = time.perf_counter()
    for a in actions:
        copying.step(a)
    out[f"warm_{agents}_copy_steps_per_s"] = agents * steps / (time.perf_counter() - t)
    single = AudioGoalEnv(**kwargs)
    single.reset(seed=0)
    t = time.perf_counter()
    for a in actions[:, 0]:
        single.step(int(a))
    out["warm_single_steps_per_s"] = steps / (time.perf_counter() - t)
    out["view_cache_mb"] = shared_cache("views").nbytes / 2**20
    out["audio_cache_mb"] = shared_cache("audio").nbytes / 2**20
    return out


def first_visit_costs(family: str) -> dict:
    """Costs of a node's first visit in ``family`` (all four headings are computed at once)."""
    from trainer.sim.datasets import ProceduralDataset
    from trainer.sim.families import get_family
    from trainer.sim.observations import audio_fft_size, binaural_audio
    from trainer.sim.spectrogram import binaural_spectrogram

    ds = ProceduralDataset(get_family(family))
    scene_id = ds.scene_ids("val")[0]
    graph = ds.scene(scene_id).graph
    nodes = np.arange(0, graph.num_nodes, max(1, graph.num_nodes // 8))[:8]
    goal = int(nodes[-1])
    ds.views(scene_id, nodes[:1], True, False)  # builds the BVH
    ds.acoustics(scene_id)
    rirs = ds.rirs(scene_id, goal, nodes)
    model = ds.acoustics(scene_id)

    def first_rirs():
        model.forget_recent()  # a first visit: no arrivals or tail kept from a call before
        return ds.rirs(scene_id, goal, nodes)

    clip = ds.sounds.spectrum("telephone", audio_fft_size(ds.fs))
    silence = np.zeros((2, ds.fs), dtype=np.float32)
    per_view, per_node = 1e3 / (4 * len(nodes)), 1e3 / len(nodes)
    out = {
        "depth_ms_per_view": per_view * timed(lambda: ds.views(scene_id, nodes, True, False)),
        "depth_rgb_ms_per_view": per_view * timed(lambda: ds.views(scene_id, nodes, True, True)),
        "rir_ms_per_node_4_headings": per_node * timed(first_rirs),
        "rir_ms_per_extra_heading": per_node / 4 * timed(lambda: ds.rirs(scene_id, goal, nodes)),
        "audio_spectrogram_ms_per_node_4_headings": per_node
        * timed(lambda: binaural_spectrogram(binaural_audio(clip, rirs, ds.fs))),
        "spectrogram_ms": 1e3 * timed(lambda: binaural_spectrogram(silence), repeat=20),
    }
    t = time.perf_counter()
    ds.acoustics(ds.scene_ids("val")[1])
    out["acoustic_model_build_ms"] = 1e3 * (time.perf_counter() - t)
    nodes_mean = float(np.mean([ds.scene(s).graph.num_nodes for s in ds.scene_ids("val")]))
    out["nodes_per_scene_mean"] = nodes_mean
    out["depth_cache_mb_per_scene"] = nodes_mean * 4 * 128 * 128 * 4 / 2**20
    out["rgb_cache_mb_per_scene"] = nodes_mean * 4 * 128 * 128 * 3 / 2**20
    spec_bytes = 4 * int(np.prod(ds.spectrogram_shape)) * 4
    out["spectrogram_cache_mb_per_goal"] = nodes_mean * spec_bytes / 2**20
    return {f"{family}/{k}": v for k, v in out.items()}


def generation_costs() -> dict:
    from trainer.sim.families import FAMILIES
    from trainer.sim.floorplan import generate_floor_plan
    from trainer.sim.mesh import build_mesh
    from trainer.sim.scene import graph_from_plan

    out = {}
    for name, fam in FAMILIES.items():
        t = time.perf_counter()
        for i in range(4):
            plan = generate_floor_plan(fam, i)
            graph_from_plan(plan)
            build_mesh(plan, np.random.default_rng(i))
        out[f"{name}/generate_ms_per_scene"] = 1e3 * (time.perf_counter() - t) / 4
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--agents", type=int, default=64)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--json", help="also write the results to this file")
    parser.add_argument(
        "--keep-cache", action="store_true", help="use $AVNAV_CACHE instead of a fresh one"
    )
    parser.add_argument(
        "--parts",
        default="generation,first-visit,vector",
        help="comma list of generation, first-visit, vector (default: all)",
    )
    args = parser.parse_args()
    parts = set(args.parts.split(","))
    unknown = parts - {"generation", "first-visit", "vector"}
    if unknown:
        parser.error(f"--parts: unknown {sorted(unknown)}")
    if not args.keep_cache:
        os.environ["AVNAV_CACHE"] = tempfile.mkdtemp(prefix="avnav-bench-")
    results = {"machine": machine()}
    print("machine:", json.dumps(results["machine"]))
    for label, fn in (
        ("generation", generation_costs),
        (
            "first-visit",
            lambda: {**first_visit_costs("replica-like"), **first_visit_costs("mp3d-like")},
        ),
        ("vector", lambda: vector_rates(args.agents, args.steps)),
    ):
        if label not in parts:
            continue
        t = time.perf_counter()
        part = fn()
        results.update(part)
        print(f"\n## {label} ({time.perf_counter() - t:.0f} s)")
        for k, v in part.items():
            print(f"{k:>55}: {v:,.2f}")
    save(results, args.json)


if __name__ == "__main__":
    main()
