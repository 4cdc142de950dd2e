"""The trainer's command line: ``python -m trainer sim ...`` (also ``avnav sim ...``).

Commands here work without the backend installed; ``backend/cli.py`` adds its own commands to
the same parser for the ``avnav`` console script.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from tqdm import tqdm


def _csv(kind: str, allowed: Sequence[str]):
    def parse(text: str) -> tuple[str, ...]:
        items = tuple(x.strip() for x in text.split(",") if x.strip())
        bad = [x for x in items if x not in allowed]
        if bad or not items:
            raise argparse.ArgumentTypeError(f"{kind} must be a comma list of {', '.join(allowed)}")
        return items

    return parse


SOUND_CHOICES = ("heard", "unheard", "unheard-original")


def _family_names() -> list[str]:
    from .sim import FAMILIES

    return sorted(FAMILIES)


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
    graph = scene.graph
    best = graph.positions[graph.shortest_path(episode.start, episode.heading, episode.goal)]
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
        image = top_down_map(scene, info["trajectory"], best)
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
                from .heuristics import run_direction_follower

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
    from .sim import AudioGoalCore, planned_bytes, prewarm_spectra, spectrum_store, tables

    core = AudioGoalCore(dataset=dataset, split=split, sounds=sounds, visual="none")
    # Said before hours of work: an unheard train split has a table per sound and goal.
    planned, budget = planned_bytes(core), spectrum_store.budget_bytes()
    used = spectrum_store.disk_bytes()[0]
    gib = 2**30
    print(f"{split}/{sounds}: {len(tables(core)):,} tables, {planned / gib:.1f} GiB when "
          f"complete (the store: {used / gib:.1f} of its {budget / gib:.0f} GiB used)")  # fmt: skip
    if budget and planned > budget - used:  # (tables already complete count twice here)
        cap = spectrum_store.BUDGET_ENV
        print(f"  more than the room left: the prewarm stops when the store is full; choose "
              f"fewer (--splits, --sounds) or raise ${cap}", file=sys.stderr)  # fmt: skip
    desc = f"{split}/{sounds}: spectrogram tables"
    written, complete, stopped = prewarm_spectra(core, lambda it: tqdm(list(it), desc=desc))
    used, _ = spectrum_store.disk_bytes()
    print(f"{split}/{sounds}: {written} tables written, {complete} already complete; the store "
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
    families = _family_names()

    p = cmds.add_parser("info", help="families, their parameters and what is cached")
    p.add_argument("--dataset", choices=families, help="one family only")
    p.add_argument("--scenes", action="store_true", help="also load every scene and count nodes")
    p.add_argument("--json", action="store_true", help="print JSON")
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
        "baselines", help="SPL / SR / SNA of the random and shortest-path agents on fixed episodes"
    )
    p.add_argument("--dataset", choices=families, default="replica-like")
    p.add_argument("--split", choices=("val", "test"), default="val")
    p.add_argument(
        "--sounds",
        choices=SOUND_CHOICES,
        default="heard",
        help="unheard-original: the first unheard split, for comparison",
    )
    p.add_argument("--episodes", type=int, default=None, help="first N episodes (default: all)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random agent")
    p.add_argument(
        "--agents",
        type=_csv("--agents", ("random", "oracle", "direction-follower")),
        default=("random", "oracle"),
        help="comma list of random, oracle, direction-follower (trains a predictor, ~2 min)",
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_sim_baselines)

    p = cmds.add_parser(
        "prewarm", help="build scenes, graphs, episode sets and views ahead of time"
    )
    p.add_argument("--dataset", choices=families, default="replica-like")
    p.add_argument(
        "--splits",
        type=_csv("--splits", ("train", "val", "test")),
        default=("train", "val", "test"),
    )
    p.add_argument(
        "--sounds", type=_csv("--sounds", ("heard", "unheard")), default=("heard", "unheard")
    )
    p.add_argument(
        "--views",
        type=_csv("--views", ("depth", "rgb", "none")),
        default=("depth",),
        help="which views to render and store (default: depth; 'none' to skip)",
    )
    p.add_argument(
        "--spectrograms",
        action="store_true",
        help="also compute every spectrogram of the splits and store it on disk (train: all "
        "goals, replica-like heard 31 GiB and ~70 min on 2 cores; capped by $AVNAV_SPECTRA_GB)",
    )
    p.set_defaults(func=cmd_sim_prewarm)

    p = cmds.add_parser(
        "export-soundspaces", help="write a procedural family in the SoundSpaces 1.0 layout"
    )
    p.add_argument("--dataset", choices=families, default="tiny")
    p.add_argument("--out", required=True, help="target folder (the SoundSpaces 'data' root)")
    p.add_argument(
        "--splits", type=_csv("--splits", ("train", "val", "test")), default=("val", "test")
    )
    p.add_argument("--sounds", type=_csv("--sounds", ("heard", "unheard")), default=("heard",))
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


# --------------------------------------------------------------------------------------------
# train / eval / presets


def _resolve_config(args):
    from .config import load_config_file, make_config, parse_set
    from .presets import PRESETS, preset_config

    overrides = parse_set(args.set or [])
    if args.seed is not None:
        overrides["seed"] = args.seed
    if args.resume:
        saved = Path(args.resume) / "config.json"
        if not saved.is_file():
            raise FileNotFoundError(f"--resume {args.resume}: no config.json (not a run folder?)")
        return make_config(json.loads(saved.read_text()), **overrides), None
    if args.config:
        base = load_config_file(args.config)
        name = args.preset
        if name:
            base = {**PRESETS[name]["config"], **base} if name in PRESETS else preset_config(name)
        return make_config(base, **overrides), name
    if not args.preset:
        raise ValueError("give --preset NAME (see `avnav presets`), --config FILE or --resume DIR")
    return preset_config(args.preset, **overrides), args.preset


def default_run_dir(name: str) -> Path:
    import os

    root = Path(os.environ.get("AVNAV_RUNS", "runs"))
    return root / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"


def cmd_train(args) -> int:
    import signal

    from .rerun_sink import RerunSink
    from .tracking import FanOut, JsonlSink
    from .train import check_resumable, effective_config, train

    config, name = _resolve_config(args)
    out = Path(args.resume or args.out or default_run_dir(name or "run"))
    # Checked before anything in the run folder is touched.
    saved = check_resumable(out, config) if args.resume else None
    out.mkdir(parents=True, exist_ok=True)
    # "auto" fields as the run trains with them (a resumed run keeps its checkpoint's).
    config = effective_config(config, saved)
    (out / "config.json").write_text(json.dumps(config.model_dump(), indent=2))
    stop = {"asked": False}

    def on_sigint(signum, frame):
        if stop["asked"]:
            raise KeyboardInterrupt
        stop["asked"] = True
        tqdm.write("stopping after this step: checkpointing (Ctrl-C again to abort)")

    previous = signal.signal(signal.SIGINT, on_sigint)
    tracker = FanOut(JsonlSink(out), RerunSink(out, dataset=config.dataset, run_name=out.name))
    bar = tqdm(total=config.num_updates, desc=out.name, unit="update")

    def on_update(update: int, values: dict) -> None:
        bar.n = update
        shown = {"fps": f"{values['perf/fps']:.0f}"}
        for key, label in (("train/success", "SR"), ("train/spl", "SPL"), ("val/spl", "val SPL")):
            if key in values:
                shown[label] = f"{values[key]:.2f}"
        bar.set_postfix(shown, refresh=True)

    try:
        result = train(
            config,
            out,
            tracker,
            resume=bool(args.resume),
            should_stop=lambda: stop["asked"],
            on_update=on_update,
        )
    except BaseException as exc:
        tracker.set_status("failed", error=f"{type(exc).__name__}: {exc}")
        raise
    finally:
        bar.close()
        tracker.close()
        signal.signal(signal.SIGINT, previous)
    if result.status == "stopped":
        print(f"stopped at update {result.update}; resume with: avnav train --resume {out}")
        return 130
    best = f", best val SPL {result.best_val_spl:.3f}" if result.best_val_spl is not None else ""
    print(f"finished {result.update} updates ({result.env_steps:,} frames){best}")
    print(f"run folder: {out} (recording.rrd, metrics.jsonl, checkpoints/)")
    return 0


def cmd_eval(args) -> int:
    from .checkpoint import load_policy
    from .evaluate import evaluate

    config, policy, ckpt = load_policy(args.checkpoint)
    if args.episodes is not None and args.episodes < 1:
        raise ValueError(f"--episodes {args.episodes}: must be at least 1")
    if args.draws < 1:
        raise ValueError(f"--draws {args.draws}: must be at least 1")
    from .sim import resolve_dataset

    fixed = resolve_dataset(config.dataset).episodes(args.split, args.sounds or config.sounds)
    available = len(fixed)
    total = min(args.episodes or available, available) * args.draws
    with tqdm(total=total, desc="episodes", leave=False, disable=args.json) as bar:
        summary, records = evaluate(
            policy,
            config,
            split=args.split,
            sounds=args.sounds,
            num_episodes=args.episodes,
            deterministic=args.greedy,
            blank=args.blank,
            blank_mode=args.blank_mode,
            seed=args.seed,
            draws=args.draws,
            progress=bar.update,
            checkpoint_update=ckpt.get("update"),
        )
    summary.update(
        checkpoint=str(args.checkpoint),
        update=ckpt.get("update"),
        split=args.split,
        sounds=args.sounds or config.sounds,
        blank=args.blank,
        blank_mode=args.blank_mode if args.blank else None,
        seeds=[args.seed + k for k in range(args.draws)],
        interval="95 % Student-t over episodes (each episode's mean over draws)",
    )
    if args.records:
        Path(args.records).write_text("".join(json.dumps(r.to_dict()) + "\n" for r in records))
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    blank = f", {args.blank} blanked ({args.blank_mode})" if args.blank else ""
    draws = f" x {args.draws} draws (seeds {args.seed}..{args.seed + args.draws - 1})"
    print(
        f"{args.checkpoint} (update {ckpt.get('update')}) on {config.dataset} {args.split}/"
        f"{summary['sounds']}{blank}, {summary['episodes']} episodes"
        f"{draws if args.draws > 1 else ''}:"
    )
    for k in ("spl", "sr", "sna", "softspl"):
        per_draw = ""
        if args.draws > 1:
            per_draw = "  draws " + " ".join(f"{100 * d[k]:.1f}" for d in summary["per_draw"])
        print(
            f"  {k.upper():>7} {100 * summary[k]:5.1f} % +- {100 * summary[k + '_ci95']:.1f}"
            + per_draw
        )
    return 0


def cmd_presets(args) -> int:
    from .config import RunConfig
    from .presets import PRESETS, preset_config

    if args.fields:
        for name, field in RunConfig.model_fields.items():
            desc = f"  {field.description}" if field.description else ""
            print(f"{name:>26} = {field.default!r}{desc}")
        return 0
    if args.show:
        print(json.dumps(preset_config(args.show).model_dump(), indent=2))
        return 0
    if args.json:
        print(
            json.dumps(
                {k: {**v, "config": preset_config(k).model_dump()} for k, v in PRESETS.items()},
                indent=2,
            )
        )
        return 0
    group = None
    for name, p in PRESETS.items():
        if p["group"] != group:
            group = p["group"]
            print(f"\n{group}")
        c = preset_config(name)
        print(f"  {name:<32} {c.total_frames / 1e6:8.2f} M frames  {p['label']}")
    return 0


def add_trainer_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train one run (no database needed)")
    p.add_argument("--preset", help="a preset name (see `avnav presets`)")
    p.add_argument("--config", help="a JSON file of RunConfig fields (over the preset, if any)")
    p.add_argument(
        "--set", action="append", metavar="KEY=VALUE", help="override a field (repeatable)"
    )
    p.add_argument("--seed", type=int, help="shorthand for --set seed=S")
    p.add_argument("--out", help="run folder (default: $AVNAV_RUNS or ./runs, /<preset>-<time>)")
    p.add_argument(
        "--resume", metavar="DIR", help="continue the run in DIR from its last checkpoint"
    )
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("eval", help="evaluate a checkpoint on the fixed val/test episodes")
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--split", choices=("val", "test"), default="val")
    p.add_argument("--sounds", choices=("heard", "unheard"), help="default: the run's")
    p.add_argument("--episodes", type=int, help="first N episodes (default: all)")
    p.add_argument("--blank", choices=("audio", "visual"), help="modality probe: blank one input")
    p.add_argument(
        "--blank-mode",
        choices=("shuffle", "mean", "zero"),
        default="shuffle",
        help="what replaces the blanked input: another episode's observation (default), the "
        "split's mean observation, or zeros",
    )
    p.add_argument("--greedy", action="store_true", help="argmax actions (SoundSpaces samples)")
    p.add_argument("--seed", type=int, default=0, help="evaluation seed of the first draw")
    p.add_argument(
        "--draws", type=int, default=1, help="play every episode this many times (seeds S..S+k-1)"
    )
    p.add_argument("--records", help="also write per-episode records (JSONL) to this file")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("presets", help="the paper's experiments and CPU-sized variants")
    p.add_argument("--show", metavar="NAME", help="print one preset's full config")
    p.add_argument("--fields", action="store_true", help="list RunConfig fields and defaults")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_presets)


def build_parser(*more_commands) -> argparse.ArgumentParser:
    """The ``avnav`` parser; each of ``more_commands`` adds sub-commands (the backend's)."""
    parser = argparse.ArgumentParser(
        prog="avnav", description="AVNav Lab: audio-visual navigation experiments."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_trainer_commands(sub)
    add_sim_commands(sub)
    for add in more_commands:
        add(sub)
    return parser


def run(
    parser: argparse.ArgumentParser, argv: Sequence[str] | None = None, errors: tuple = ()
) -> int:
    """Parse and dispatch; library errors (and ``errors``) become one clear line, status 2."""
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError, *errors) as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def main(argv: Sequence[str] | None = None) -> int:
    return run(build_parser(), argv)
