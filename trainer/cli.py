"""The command line: ``python -m trainer ...`` (also ``avnav ...``): train, evaluate, presets,
and the simulator's own commands (``trainer/sim_cli.py``).

Commands here work without the backend installed; ``backend/cli.py`` adds its own commands to
the same parser for the ``avnav`` console script.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from tqdm import tqdm

from .cli_options import config_sources, fixed_episodes, json_output
from .files import RunFault
from .sim_cli import add_sim_commands

# --------------------------------------------------------------------------------------------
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

    config, name = _resolve_config(args)  # a mistake is said before torch is imported (~2 s)

    from .rerun_sink import RerunSink
    from .tracking import FanOut, JsonlSink
    from .train import check_resumable, effective_config, train

    out = Path(args.resume or args.out or default_run_dir(name or "run"))
    # Checked before anything in the run folder is touched (and the checkpoint it picks is the
    # one train() resumes from, so the damaged ones it skips are said once).
    resume, saved = check_resumable(out, config) if args.resume else (False, None)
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
            resume=resume,
            should_stop=lambda: stop["asked"],
            on_update=on_update,
        )
    except BaseException as exc:
        error = str(exc) if isinstance(exc, RunFault) else f"{type(exc).__name__}: {exc}"
        with contextlib.suppress(RunFault):  # the full disk that failed the run fails this too
            tracker.set_status("failed", error=error)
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

    if args.sweeps:
        from .presets import SWEEP_PRESETS

        if args.json:
            print(json.dumps(SWEEP_PRESETS, indent=2))
            return 0
        for name, p in SWEEP_PRESETS.items():
            grid = " ".join(f"{k}={','.join(map(str, v))}" for k, v in p["grid"].items())
            print(f"  {name:<18} {p['preset']:<26} {grid} x {p['seeds']} seeds  {p['label']}")
        return 0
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
    p = sub.add_parser(
        "train", help="train one run (no database needed)", parents=[config_sources()]
    )
    p.add_argument("--seed", type=int, help="shorthand for --set seed=S")
    p.add_argument("--out", help="run folder (default: $AVNAV_RUNS or ./runs, /<preset>-<time>)")
    p.add_argument(
        "--resume", metavar="DIR", help="continue the run in DIR from its last checkpoint"
    )
    p.set_defaults(func=cmd_train)

    p = sub.add_parser(
        "eval",
        help="evaluate a checkpoint on the fixed val/test episodes",
        parents=[
            fixed_episodes("evaluation seed of the first draw"),
            json_output("print the summary as JSON"),
        ],
    )
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--sounds", choices=("heard", "unheard"), help="default: the run's")
    p.add_argument("--blank", choices=("audio", "visual"), help="modality probe: blank one input")
    p.add_argument(
        "--blank-mode",
        choices=("shuffle", "mean", "zero"),
        default="shuffle",
        help="what replaces the blanked input: another episode's observation (default), the "
        "split's mean observation, or zeros",
    )
    p.add_argument("--greedy", action="store_true", help="argmax actions (SoundSpaces samples)")
    p.add_argument(
        "--draws", type=int, default=1, help="play every episode this many times (seeds S..S+k-1)"
    )
    p.add_argument("--records", help="also write per-episode records (JSONL) to this file")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser(
        "presets", help="the paper's experiments and CPU-sized variants", parents=[json_output()]
    )
    p.add_argument("--show", metavar="NAME", help="print one preset's full config")
    p.add_argument("--fields", action="store_true", help="list RunConfig fields and defaults")
    p.add_argument(
        "--sweeps", action="store_true", help="list the sweep presets (`submit --sweep-preset`)"
    )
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
    except (ValueError, FileNotFoundError, RunFault, *errors) as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader left early (`avnav runs | head`): stop quietly, as Unix tools do. What
        # is still buffered goes nowhere, so the exit's flush does not fail a second time.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE: what a shell reports for a tool its reader left


def main(argv: Sequence[str] | None = None) -> int:
    return run(build_parser(), argv)
