"""``avnav sim ...``: the simulator on its own (info, a demo, baselines, prewarming, export).

These commands need neither training nor the backend; ``trainer/cli.py`` adds them to the
``avnav`` parser.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .cli_options import SOUND_CHOICES, csv_choices, family_names, fixed_episodes, json_output

# --------------------------------------------------------------------------------------------
# --------------------------------------------------------------------------------------------
# sim info


def cmd_sim_info(args) -> int:
    from .sim import FAMILIES, cache, get_family

    families = [get_family(args.dataset)] if args.dataset else list(FAMILIES.values())
    rows = []
    for f in families:
        cached = [
            i
            for i in range(f.num_scenes)
            if (cache.scene_dir(f.scene_id(i)) / "graph.npz").exists()
        ]
        row = {
            "family": f.name,
            "scenes": dict(zip(("train", "val", "test"), f.counts, strict=True)),
            "grid_m": f.grid,
            "sample_rate_hz": f.fs,
            "spectrogram": list(f.spectrogram_shape),
            "footprint_m": list(f.size),
            "rooms": list(f.rooms),
            "cached_scenes": len(cached),
        }
        if args.scenes:
            from .sim import load_scene

            nodes = [
                load_scene(f, i).graph.num_nodes
                for i in tqdm(range(f.num_scenes), desc=f"scenes {f.name}", disable=args.json)
            ]
            row["nodes_per_scene"] = {
                "min": min(nodes),
                "mean": float(np.mean(nodes)),
                "max": max(nodes),
            }
        rows.append(row)
    from .sim import spectrum_store

    used, files = spectrum_store.disk_bytes()
    store = {"path": str(spectrum_store.root()), "tables": len(files), "bytes": used,
             "budget_bytes": spectrum_store.budget_bytes()}  # fmt: skip
    if args.json:
        print(json.dumps({"cache": str(cache.cache_root()), "spectrograms": store,
                          "families": rows}, indent=2))  # fmt: skip
        return 0
    print(f"cache: {cache.cache_root()}")
    print(f"spectrograms on disk: {len(files)} tables, {used / 2**30:.1f} of "
          f"{store['budget_bytes'] / 2**30:.0f} GiB (${spectrum_store.BUDGET_ENV})")  # fmt: skip
    for r in rows:
        s = r["scenes"]
        print(
            f"{r['family']:>13}: {sum(s.values())} scenes ({s['train']}/{s['val']}/{s['test']}), "
            f"grid {r['grid_m']} m, {r['sample_rate_hz']} Hz, spectrogram "
            f"{'x'.join(map(str, r['spectrogram']))}, footprint {r['footprint_m'][0]}-"
            f"{r['footprint_m'][1]} m, {r['rooms'][0]}-{r['rooms'][1]} rooms, "
            f"{r['cached_scenes']} cached"
        )
        if "nodes_per_scene" in r:
            n = r["nodes_per_scene"]
            print(f"{'':>15}nodes per scene: {n['min']}-{n['max']} (mean {n['mean']:.0f})")
    return 0


# --------------------------------------------------------------------------------------------
# sim demo


def _play(env, episode_id: str, policy) -> dict:
    env.reset(options={"episode_id": episode_id})
    while True:
        obs, _, terminated, truncated, info = env.step(policy())
        if terminated or truncated:
            return info


def cmd_sim_demo(args) -> int:
    from .sim import AudioGoalEnv, oracle_action, random_action, save_png, top_down_map

    env = AudioGoalEnv(dataset=args.dataset, split=args.split, sounds=args.sounds, visual="depth")
    core = env.core
    if not 0 <= args.episode < len(core.fixed_episodes):
        raise ValueError(f"--episode {args.episode} is outside 0..{len(core.fixed_episodes) - 1}")
    episode = core.fixed_episodes[args.episode]
    scene = core.dataset.scene(episode.scene_id)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    print(
        f"episode {episode.episode_id} in {episode.scene_id}: sound {episode.sound!r}, "
        f"geodesic {episode.geodesic_distance:.1f} m, n* = {episode.num_action}"
    )
    obs, _ = env.reset(options={"episode_id": episode.episode_id})
    print("observations: " + ", ".join(f"{k} {tuple(v.shape)} {v.dtype}" for k, v in obs.items()))
    results = {}
    images = []
    for name, policy in (
        ("random", lambda: random_action(core, 0, rng)),
        ("shortest-path", lambda: oracle_action(core, 0)),
    ):
        t = time.perf_counter()
        info = _play(env, episode.episode_id, policy)
        elapsed = time.perf_counter() - t
        results[name] = info
        image = top_down_map(scene, info["trajectory"], np.array(info["shortest_path"]))
        save_png(image, out / f"demo_{name}.png")
        images.append(image)
        print(
            f"{name:>14}: SR {info['success']:.0%}  SPL {info['spl']:.3f}  SNA {info['sna']:.3f}  "
            f"SoftSPL {info['softspl']:.3f}  steps {info['num_steps']:>3}  "
            f"({info['num_steps'] / elapsed:.0f} steps/s, cold caches)"
        )
    gap = np.full((images[0].shape[0], 8, 3), 255, dtype=np.uint8)
    save_png(np.concatenate([images[0], gap, images[1]], axis=1), out / "demo.png")
    print(
        f"top-down maps: {out / 'demo.png'} (left: random, right: shortest path; green = shortest)"
    )
    return 0


# --------------------------------------------------------------------------------------------
# sim baselines


def cmd_sim_baselines(args) -> int:
    from .sim import run_agent
    from .stats import episode_intervals

    rows = {}
    for agent in args.agents:
        with tqdm(total=args.episodes, desc=agent, leave=False) as bar:
            kwargs = dict(
                dataset=args.dataset,
                split=args.split,
                sounds=args.sounds,
                num_episodes=args.episodes,
                seed=args.seed,
                progress=bar.update,
            )
            if agent == "direction-follower":
                from .direction_follower import run_direction_follower

                infos = run_direction_follower(**kwargs)
            else:
                infos = run_agent(agent, **kwargs)
        rows[agent] = {k: (iv.mean, iv.half) for k, iv in episode_intervals(infos).items()}
        rows[agent]["episodes"] = len(infos)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{args.dataset} {args.split}/{args.sounds}, mean +- 95 % interval (%):")
    for agent, r in rows.items():
        cells = "  ".join(
            f"{k.upper() if k != 'success' else 'SR'} {100 * m:5.1f} +- {100 * h:4.1f}"
            for k, (m, h) in ((k, r[k]) for k in ("spl", "success", "sna"))
        )
        print(f"{agent:>18} ({r['episodes']} episodes): {cells}")
    return 0


# --------------------------------------------------------------------------------------------
# sim sound-split


def cmd_sim_sound_split(args) -> int:
    from .sim import sound_split, sounds

    print(sound_split.table())
    if args.search is not None:
        if args.search < 1:
            raise ValueError(f"--search {args.search}: give a number of seeds >= 1")
        seed, worst = sound_split.search(args.search)
        print(f"best of seeds 0..{args.search - 1}: {seed} (smallest KS p {worst:.2f}); "
              f"in use: UNHEARD_SEED = {sounds.UNHEARD_SEED}")  # fmt: skip
    return 0


# --------------------------------------------------------------------------------------------
# sim prewarm


def cmd_sim_prewarm(args) -> int:
    from .sim import ProceduralDataset, get_family

    dataset = ProceduralDataset(get_family(args.dataset))
    depth, rgb = "depth" in args.views, "rgb" in args.views
    for split in args.splits:
        ids = dataset.scene_ids(split)
        for scene_id in tqdm(ids, desc=f"{split}: scenes and graphs"):
            _ = dataset.scene(scene_id).graph.hops
        if split != "train":
            for sounds in args.sounds:
                t = time.perf_counter()
                eps = dataset.episodes(split, sounds)
                print(f"{split}/{sounds}: {len(eps)} episodes ({time.perf_counter() - t:.1f} s)")
        if depth or rgb:
            for scene_id in tqdm(ids, desc=f"{split}: views ({'+'.join(args.views)})"):
                if dataset.stored_views(scene_id, depth, rgb) is None:
                    dataset.store_views(scene_id, depth, rgb)
        if args.spectrograms:
            for sounds in args.sounds:
                if not prewarm_spectrograms(args.dataset, split, sounds):
                    return 1
    return 0


def prewarm_spectrograms(dataset: str, split: str, sounds: str) -> bool:
    from .sim import (
        AudioGoalCore,
        goals,
        planned_bytes,
        planned_rir_bytes,
        prewarm_rirs,
        prewarm_spectra,
        spectrum_store,
        tables,
    )

    core = AudioGoalCore(dataset=dataset, split=split, sounds=sounds, visual="none")
    # A split that plays several sounds at every goal (unheard train: 73) stores each goal's
    # RIRs, which all its sounds read, instead of a spectrogram table per (goal, sound).
    per_goal = not core.fixed_episodes and len(core.sound_names) > 1
    what, count = ("RIR tables", len(goals(core))) if per_goal else ("tables", len(tables(core)))
    planned = planned_rir_bytes(core) if per_goal else planned_bytes(core)
    # Said before hours of work: an unheard train split is large.
    budget, used = spectrum_store.budget_bytes(), spectrum_store.disk_bytes()[0]
    gib = 2**30
    print(f"{split}/{sounds}: {count:,} {what}, {planned / gib:.1f} GiB when "
          f"complete (the store: {used / gib:.1f} of its {budget / gib:.0f} GiB used)")  # fmt: skip
    if budget and planned > budget - used:  # (tables already complete count twice here)
        cap = spectrum_store.BUDGET_ENV
        print(f"  more than the room left: the prewarm stops when the store is full; choose "
              f"fewer (--splits, --sounds) or raise ${cap}", file=sys.stderr)  # fmt: skip
    desc = f"{split}/{sounds}: {'RIR' if per_goal else 'spectrogram'} tables"
    prewarm = prewarm_rirs if per_goal else prewarm_spectra
    written, complete, stopped = prewarm(core, lambda it: tqdm(list(it), desc=desc))
    used, _ = spectrum_store.disk_bytes()
    print(f"{split}/{sounds}: {written} {what} written, {complete} already complete; the store "
          f"takes {used / 2**30:.1f} GiB in {spectrum_store.root()}")  # fmt: skip
    if stopped:
        print(f"stopped early: {stopped}", file=sys.stderr)
    return stopped is None


# --------------------------------------------------------------------------------------------
# sim export-soundspaces


def cmd_sim_export(args) -> int:
    from .sim import export_soundspaces

    bars: list[tqdm] = []

    def progress(label: str, total: int):
        bar = tqdm(total=total, desc=label, leave=False)
        bars.append(bar)
        return bar.update

    counts = export_soundspaces(
        args.dataset,
        args.out,
        splits=args.splits,
        sounds=args.sounds,
        max_episodes=args.max_episodes,
        views=args.views,
        progress=progress,
    )
    for bar in bars:
        bar.close()
    print(
        f"wrote {counts['episodes']} episodes, {counts['scenes']} scenes, "
        f"{counts['rirs']} RIR files and {counts['sounds']} sounds to {args.out}; "
        f"read it back with dataset='soundspaces:{args.out}'"
    )
    return 0


# --------------------------------------------------------------------------------------------


def add_sim_commands(sub: argparse._SubParsersAction) -> None:
    sim = sub.add_parser(
        "sim", help="the simulator on its own", description="The simulator on its own."
    )
    cmds = sim.add_subparsers(dest="sim_command", required=True, metavar="COMMAND")
    families = family_names()

    p = cmds.add_parser(
        "info", help="families, their parameters and what is cached", parents=[json_output()]
    )
    p.add_argument("--dataset", choices=families, help="one family only")
    p.add_argument("--scenes", action="store_true", help="also load every scene and count nodes")
    p.set_defaults(func=cmd_sim_info)

    p = cmds.add_parser(
        "demo", help="one episode of a random and a shortest-path agent, with top-down maps"
    )
    p.add_argument("--dataset", choices=families, default="replica-like")
    p.add_argument("--split", choices=("val", "test"), default="val")
    p.add_argument("--sounds", choices=SOUND_CHOICES, default="heard")
    p.add_argument("--episode", type=int, default=0, help="index into the fixed episodes")
    p.add_argument("--seed", type=int, default=0, help="seed of the random agent")
    p.add_argument("--out", default="demo", help="folder for the PNG maps (default: ./demo)")
    p.set_defaults(func=cmd_sim_demo)

    p = cmds.add_parser(
        "baselines",
        help="SPL / SR / SNA of the random and shortest-path agents on fixed episodes",
        parents=[fixed_episodes("seed of the random agent"), json_output()],
    )
    p.add_argument("--dataset", choices=families, default="replica-like")
    p.add_argument(
        "--sounds",
        choices=SOUND_CHOICES,
        default="heard",
        help="unheard-original: the first unheard split, for comparison",
    )
    p.add_argument(
        "--agents",
        type=csv_choices("--agents", ("random", "oracle", "direction-follower")),
        default=("random", "oracle"),
        help="comma list of random, oracle, direction-follower (trains a predictor, ~2 min)",
    )
    p.set_defaults(func=cmd_sim_baselines)

    p = cmds.add_parser(
        "prewarm", help="build scenes, graphs, episode sets and views ahead of time"
    )
    p.add_argument("--dataset", choices=families, default="replica-like")
    p.add_argument(
        "--splits",
        type=csv_choices("--splits", ("train", "val", "test")),
        default=("train", "val", "test"),
    )
    p.add_argument(
        "--sounds", type=csv_choices("--sounds", ("heard", "unheard")), default=("heard", "unheard")
    )
    p.add_argument(
        "--views",
        type=csv_choices("--views", ("depth", "rgb", "none")),
        default=("depth",),
        help="which views to render and store (default: depth; 'none' to skip)",
    )
    p.add_argument(
        "--spectrograms",
        action="store_true",
        help="also compute every spectrogram of the splits and store it on disk (train: all "
        "goals, replica-like heard 31 GiB and ~70 min on 2 cores; unheard train: every goal's "
        "RIRs, which all its sounds share; capped by $AVNAV_SPECTRA_GB)",
    )
    p.set_defaults(func=cmd_sim_prewarm)

    p = cmds.add_parser(
        "export-soundspaces", help="write a procedural family in the SoundSpaces 1.0 layout"
    )
    p.add_argument("--dataset", choices=families, default="tiny")
    p.add_argument("--out", required=True, help="target folder (the SoundSpaces 'data' root)")
    p.add_argument(
        "--splits", type=csv_choices("--splits", ("train", "val", "test")), default=("val", "test")
    )
    p.add_argument(
        "--sounds", type=csv_choices("--sounds", ("heard", "unheard")), default=("heard",)
    )
    p.add_argument(
        "--max-episodes", type=int, default=None, help="episodes per split (default: all)"
    )
    p.add_argument("--views", action="store_true", help="also write the observation pickles")
    p.set_defaults(func=cmd_sim_export)

    p = cmds.add_parser(
        "sound-split", help="statistics of the unheard sound split (and the seed search)"
    )
    p.add_argument(
        "--search", type=int, metavar="N", help="also search seeds 0..N-1 for the best balance"
    )
    p.set_defaults(func=cmd_sim_sound_split)
