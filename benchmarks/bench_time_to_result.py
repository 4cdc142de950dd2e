"""Time to result: minutes and frames until val SPL first reaches a target, two configs at once.

    python benchmarks/bench_time_to_result.py --out DIR [--seeds 0 1 2] [--target 0.60] \\
        [--baseline PRESET] [--candidate PRESET] [--set-baseline K=V] [--set-candidate K=V] \\
        [--check-frames 25600] [--max-frames N] [--full]

By default both sides are ``replica-depth-concat-quick``: the baseline with the settings it had
until 2026-12-15 (16 envs x 64 steps, 4 PPO epochs x 2 mini-batches, fp32: ``BASELINE_SETS``),
the candidate as it is now (32 envs x 32 steps, 1 epoch x 8 mini-batches, bf16 where the
hardware has it); ``--set-candidate precision=fp32`` tells precision apart.

Each (config, seed) trains in a fresh ``avnav train`` process, one at a time, the two sides
interleaved (baseline seed 0, candidate seed 0, baseline seed 1, ...) so that whatever else the
machine does falls on both alike. Every ``--check-frames`` frames the run is scored on all 500
val episodes (the deterministic evaluation of docs/TRAINING.md, sampled actions, the task's
step limit). A run's time to result is the first check with val SPL >= ``--target``:

* ``train_minutes``: the training time until then (each update's rollout and PPO, from its
  ``perf/fps``), the figure a preset changes; the val checks are this benchmark's instrument
  and are reported apart (``eval_minutes``: the same checks cost both sides the same);
* ``frames``: environment frames until then.

Without ``--full`` a run is stopped (checkpointed, Ctrl-C style) at its first check over the
target; with it, runs go to their preset's end (runs stopped at the target by an earlier
invocation resume from there) and the final val SPL of the two sides is compared (Welch over
seeds). A run that never reaches the target counts as its whole length (censored, marked);
``--max-frames`` stops such a run at its first check past N frames instead of its preset's end
(censored there: its time is a lower bound). The benchmark is resumable: rerun the same command
and finished runs are kept, an interrupted one resumes from its checkpoint (``summary.json``
names the machine of every run). ``--set-baseline`` / ``--set-candidate KEY=VALUE`` override
preset fields.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from machine import describe

ROOT = Path(__file__).resolve().parents[1]
VAL_EPISODES = 500  # all of them
# The defaults: the replica-like quick preset as every run trained it until 2026-12-15 (16 envs
# x 64 steps, 4 PPO epochs x 2 mini-batches, fp32) against the preset as it is now (32 envs x
# 32 steps, one epoch in 8 mini-batches, bf16 where the hardware has it): 7.4x faster to val
# SPL 0.60 over three seeds in one invocation (docs/BENCHMARKS.md). One epoch at lr 1e-3 in 2
# mini-batches collapsed (seed 0: val SPL 0.54 at update 75, 0.00 at 100).
BASELINE_SETS = [
    "num_envs=16", "rollout_steps=64", "ppo_epochs=4", "num_mini_batch=2", "precision=fp32",
]  # fmt: skip
CANDIDATE_SETS: list[str] = []


def side_config(preset: str, sets: list[str], check_frames: int) -> tuple[list[str], dict]:
    """The ``avnav train`` arguments for one side and its resolved config."""
    from trainer.config import parse_set
    from trainer.presets import preset_config

    overrides = parse_set(sets)
    config = preset_config(preset, **overrides)
    per_update = config.num_envs * config.rollout_steps
    if check_frames % per_update:
        raise SystemExit(
            f"--check-frames {check_frames} is not a whole number of {preset}'s updates "
            f"({config.num_envs} envs x {config.rollout_steps} steps = {per_update} frames)"
        )
    checks = {
        "eval_interval": check_frames // per_update,
        "eval_episodes": VAL_EPISODES,
        "test_episodes": 0,
    }
    args = ["--preset", preset]
    for k, v in {**overrides, **checks}.items():
        args += ["--set", f"{k}={json.dumps(v)}"]
    return args, preset_config(preset, **overrides, **checks).model_dump()


def read_metrics(folder: Path) -> list[dict]:
    from trainer.tracking import read_jsonl

    path = folder / "metrics.jsonl"
    return read_jsonl(path) if path.is_file() else []


def time_to_result(lines: list[dict], target: float, per_update: int) -> dict:
    """Frames, training and evaluation minutes until the first val check at or over
    ``target`` (or over the whole run if none is: ``reached`` False)."""
    train_s = eval_s = 0.0
    checks = []
    last = {"update": 0, "env_steps": 0}
    for last in lines:
        if "perf/fps" in last:
            train_s += per_update / last["perf/fps"]
        if "val/spl" in last:
            eval_s += last.get("perf/eval_seconds", 0.0)
            checks.append((last["update"], last["val/spl"]))
            if last["val/spl"] >= target:
                break
    reached = bool(checks) and checks[-1][1] >= target
    return {
        "reached": reached,
        "update": last["update"],
        "frames": last["env_steps"],
        "train_minutes": train_s / 60,
        "eval_minutes": eval_s / 60,
        "checks": checks,
    }


def should_stop(lines: list[dict], target: float, max_frames: int | None) -> bool:
    """At a val check at or over ``target``, or past ``max_frames``."""
    checks = [x for x in lines if "val/spl" in x]
    if not checks:
        return False
    if max(x["val/spl"] for x in checks) >= target:
        return True
    return max_frames is not None and checks[-1]["env_steps"] >= max_frames


def train_once(
    folder: Path, args: list[str], target: float, full: bool, log, max_frames: int | None = None
) -> int:
    """One fresh ``avnav train`` process (resuming the folder's checkpoint if it has one);
    without ``full`` it is told to stop at its first val check over ``target`` (or past
    ``max_frames``)."""
    resume = (folder / "checkpoints").is_dir() and any((folder / "checkpoints").glob("ckpt_*.pt"))
    cmd = [sys.executable, "-m", "trainer", "train"]
    cmd += ["--resume", str(folder)] if resume else [*args, "--out", str(folder)]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    stopping = False
    try:
        while proc.poll() is None:
            time.sleep(5)
            if not full and not stopping:
                if should_stop(read_metrics(folder), target, max_frames):
                    proc.send_signal(signal.SIGINT)  # checkpoint and stop after this step
                    stopping = True
    except KeyboardInterrupt:  # Ctrl-C: the run checkpoints (it got the signal too)
        proc.wait()
        raise SystemExit(f"stopped; the same command resumes {folder.name}") from None
    if proc.returncode == 130 and not stopping:  # stopped by someone else: not a result
        raise SystemExit(f"{folder.name} was stopped before its end; the same command resumes it")
    return proc.returncode


def final_val_spl(lines: list[dict]) -> float | None:
    checks = [x["val/spl"] for x in lines if "val/spl" in x]
    return checks[-1] if checks else None


def summarise(results: dict, sides: dict, target: float, full: bool) -> dict:
    from trainer.stats import t_interval, welch

    out: dict = {"target": target, "sides": {}}
    finals: dict[str, list[float]] = {}
    for side in sides:
        rows = [r for r in results.values() if r["side"] == side and r.get("done")]
        if not rows:
            continue
        minutes = [r["result"]["train_minutes"] for r in rows]
        out["sides"][side] = {
            "preset": sides[side]["preset"],
            "runs": len(rows),
            "reached": sum(r["result"]["reached"] for r in rows),
            "median_train_minutes": float(np.median(minutes)),
            "median_frames": float(np.median([r["result"]["frames"] for r in rows])),
            "median_eval_minutes": float(np.median([r["result"]["eval_minutes"] for r in rows])),
            "train_fps_mean": float(np.mean([r["train_fps_mean"] for r in rows])),
        }
        finals[side] = [r["final_val_spl"] for r in rows if r.get("final_val_spl") is not None]
        if full and finals[side]:
            out["sides"][side]["final_val_spl"] = t_interval(finals[side]).to_dict()
    both = out["sides"]
    if "baseline" in both and "candidate" in both:
        b, c = both["baseline"], both["candidate"]
        out["speedup_median"] = b["median_train_minutes"] / c["median_train_minutes"]
        if full and min(len(finals["candidate"]), len(finals["baseline"])) >= 2:
            test = welch(finals["candidate"], finals["baseline"])
            out["final_val_spl_difference"] = {**test.difference.to_dict(), "p": test.p}
    return out


def print_table(results: dict, summary: dict) -> None:
    print(
        f"\n{'run':<16} {'reached':>7} {'update':>6} {'frames':>9} {'train min':>9} "
        f"{'eval min':>8} {'fps':>6} {'final val SPL':>13}"
    )
    for name, r in sorted(results.items()):
        if not r.get("done"):
            continue
        res = r["result"]
        final = r.get("final_val_spl")
        print(
            f"{name:<16} {'yes' if res['reached'] else 'NO':>7} {res['update']:>6} "
            f"{res['frames']:>9,} {res['train_minutes']:>9.1f} {res['eval_minutes']:>8.1f} "
            f"{r['train_fps_mean']:>6.0f} {'' if final is None else f'{final:.3f}':>13}"
        )
    for side, s in summary["sides"].items():
        print(
            f"{side}: {s['preset']}, median {s['median_train_minutes']:.1f} training minutes "
            f"and {s['median_frames']:,.0f} frames to val SPL {summary['target']:.2f} "
            f"({s['reached']}/{s['runs']} reached it)"
        )
    if "speedup_median" in summary:
        print(
            f"candidate / baseline: {1 / summary['speedup_median']:.2f} of the training time "
            f"({summary['speedup_median']:.2f}x faster)"
        )
    if "final_val_spl_difference" in summary:
        d = summary["final_val_spl_difference"]
        print(
            f"final val SPL, candidate - baseline: {d['mean']:+.3f} "
            f"[{d['low']:+.3f}, {d['high']:+.3f}] (Welch over seeds, p {d['p']:.2f})"
        )


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", required=True, type=Path, help="folder for the runs and results")
    parser.add_argument("--baseline", default="replica-depth-concat-quick")
    parser.add_argument("--candidate", default="replica-depth-concat-quick")
    parser.add_argument(
        "--set-baseline",
        action="append",
        metavar="KEY=VALUE",
        help=f"default: {' '.join(BASELINE_SETS)} (the quick preset as it ran until 2026-12-15)",
    )
    parser.add_argument(
        "--set-candidate",
        action="append",
        metavar="KEY=VALUE",
        help="default: none (the preset as it is)",
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--target", type=float, default=0.60, help="val SPL (0-1)")
    parser.add_argument(
        "--check-frames",
        type=int,
        default=25_600,
        help="frames between val checks (the same for both sides)",
    )
    parser.add_argument(
        "--full",
        action="store_true",
        help="train to each preset's end and compare the final val SPL",
    )
    parser.add_argument(
        "--max-frames",
        type=int,
        help="stop a run that has not reached the target at its first check past this many "
        "frames (censored; default: the preset's end)",
    )
    parser.add_argument("--only", choices=("baseline", "candidate"), help="run one side only")
    args = parser.parse_args()
    if args.set_baseline is None:
        args.set_baseline = list(BASELINE_SETS)
    if args.set_candidate is None:
        args.set_candidate = list(CANDIDATE_SETS)
    if not 0 < args.target <= 1:
        parser.error(f"--target {args.target}: a val SPL between 0 and 1 (e.g. 0.60)")
    if args.max_frames is not None and args.full:
        parser.error("--max-frames stops runs early; --full trains them to their end")
    if args.max_frames is not None and args.max_frames < args.check_frames:
        parser.error(f"--max-frames {args.max_frames} is below one --check-frames interval")
    from trainer.presets import PRESETS

    for name in (args.baseline, args.candidate):
        if name not in PRESETS:
            parser.error(f"preset {name!r} is unknown; `avnav presets` lists them")
    sides = {}
    for side, preset, sets in (
        ("baseline", args.baseline, args.set_baseline),
        ("candidate", args.candidate, args.set_candidate),
    ):
        if args.only and side != args.only:
            continue
        cli, config = side_config(preset, sets, args.check_frames)
        sides[side] = {"preset": preset, "args": cli, "config": config}
    args.out.mkdir(parents=True, exist_ok=True)
    results_path = args.out / "summary.json"
    saved = json.loads(results_path.read_text()) if results_path.is_file() else {}
    results = saved.get("runs", {})
    machine = describe()

    def write_summary() -> dict:
        summary = summarise(results, sides, args.target, args.full)
        results_path.write_text(json.dumps({"runs": results, **summary}, indent=2))
        return summary

    for seed in args.seeds:
        for side, spec in sides.items():
            name = f"{side}-s{seed}"
            done = results.get(name, {})
            if done.get("done") and (done.get("full") or not args.full):
                continue  # (a run stopped at the target goes on to its end under --full)
            folder = args.out / name
            run_args = [*spec["args"], "--seed", str(seed)]
            config = spec["config"]
            per_update = config["num_envs"] * config["rollout_steps"]
            print(
                f"{name}: {spec['preset']} seed {seed} -> {folder} (log {folder}.log)", flush=True
            )
            with open(f"{folder}.log", "a") as log:
                code = train_once(folder, run_args, args.target, args.full, log, args.max_frames)
            lines = read_metrics(folder)
            if code not in (0, 130):
                print(f"{name}: avnav train exited {code}; see {folder}.log", file=sys.stderr)
                return 1
            result = time_to_result(lines, args.target, per_update)
            fps = [x["perf/fps"] for x in lines if "perf/fps" in x]
            results[name] = {
                "side": side,
                "seed": seed,
                "preset": spec["preset"],
                "config": config,
                "done": True,
                "full": args.full,
                "result": result,
                "train_fps_mean": float(np.mean(fps)),
                "final_val_spl": final_val_spl(lines) if args.full else None,
                "machine": machine,
            }
            print(
                f"{name}: {'reached' if result['reached'] else 'did NOT reach'} val SPL "
                f"{args.target:.2f} at update {result['update']} ({result['frames']:,} frames, "
                f"{result['train_minutes']:.1f} training minutes)",
                flush=True,
            )
            write_summary()  # after every run: a later invocation resumes from here
    machines = {r["machine"]["cpu"] for r in results.values()}
    if len(machines) > 1:
        print(f"warning: runs from {len(machines)} machines ({', '.join(machines)})")
    print_table(results, write_summary())
    return 0


if __name__ == "__main__":
    sys.exit(main())
