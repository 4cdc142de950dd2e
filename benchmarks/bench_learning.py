"""Does training learn? CRFN and the SoundSpaces baseline against the heuristic rows.

    python benchmarks/bench_learning.py tiny      # tiny heard: both should reach val SR >= 0.8
    python benchmarks/bench_learning.py replica   # replica-like heard: quick presets vs Random, DF

Each run trains a ``*-quick`` preset in ``runs/bench-learning/`` (``--updates`` overrides its
length), then evaluates the best-val checkpoint on all 1,000 fixed test episodes (``--split``),
3 draws averaged (``--draws``), sampled actions, as SoundSpaces reports. ``replica`` also plays
the Random agent and a trained Direction Follower on the same episodes. Prints a table and,
with ``--json``, writes it. Wall-clock minutes and frames are
reported per run (this is a 2-core benchmark; results go to docs/BENCHMARKS.md).

Every row's per-episode records go to ``<out>/records/<row>.jsonl``, so another checkpoint
(``avnav eval --records``) can be paired against the same Direction Follower run with
``python benchmarks/bench_learning.py paired A.jsonl B.jsonl``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from itertools import pairwise
from pathlib import Path

import numpy as np
from machine import describe, save


def summary(infos) -> dict[str, float]:
    return {k: float(np.mean([i[k] for i in infos])) for k in ("spl", "success", "sna")}


def as_dicts(records) -> list[dict]:
    """Evaluation records (``EpisodeRecord``) and heuristic infos (dicts) as dicts."""
    return [r if isinstance(r, dict) else r.to_dict() for r in records]


def by_episode(records: list[dict], key: str) -> dict[str, float]:
    """Each episode's ``key`` averaged over the evaluation draws the records hold."""
    values: dict[str, list[float]] = {}
    for r in records:
        values.setdefault(str(r["episode_id"]), []).append(r[key])
    return {e: float(np.mean(v)) for e, v in values.items()}


def paired(a: list[dict], b: list[dict]) -> dict[str, dict[str, float]]:
    """Per-episode differences a - b on the same episodes (each averaged over its draws):
    mean and 95 % Student-t interval over episodes."""
    from trainer.stats import paired_t

    other = {str(r["episode_id"]): r for r in b}
    for r in a:  # pairing only means something on the same episodes
        twin = other.get(str(r["episode_id"]))
        if twin is None or twin["scene_id"] != r["scene_id"]:
            raise ValueError(f"no episode {r['episode_id']} in {r['scene_id']} on the other side")
    out = {}
    for key in ("spl", "success", "sna"):
        mine, theirs = by_episode(a, key), by_episode(b, key)
        test = paired_t([mine[e] - theirs[e] for e in mine])
        out[key] = {"diff": test.difference.mean, "ci95": test.difference.half, "p": test.p}
    return out


def turns_per_forward(records: list[dict]) -> dict[str, float]:
    """Over successful episodes: turns per forward move of the agent's trajectory and, where
    the records hold it, of the fewest-action path (its n* actions less the moves and STOP)."""
    won = [r for r in records if r["success"] > 0 and "trajectory" in r]
    out = {}
    if won:
        steps = [(a, b) for r in won for a, b in pairwise(r["trajectory"])]
        out["agent"] = sum(a[2] != b[2] for a, b in steps) / sum(a[:2] != b[:2] for a, b in steps)
    if won and all("shortest_path" in r for r in won):
        moves = sum(len(r["shortest_path"]) - 1 for r in won)
        out["fewest_actions"] = (sum(r["num_action"] for r in won) - moves - len(won)) / moves
    return out


def write_records(path: Path, records: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    # The heuristics' infos hold numpy scalars: ``.item()`` turns them into Python numbers.
    path.write_text("".join(json.dumps(r, default=lambda x: x.item()) + "\n" for r in records))


def paired_files(a: str, b: str) -> None:
    """Print both files' summaries and turn rates, and the paired differences A - B."""
    left, right = ([json.loads(line) for line in Path(f).read_text().splitlines()] for f in (a, b))
    try:
        diffs = paired(left, right)
    except ValueError as exc:
        sys.exit(f"{a} vs {b}: {exc}")
    sides = {
        f: {**summary(r), "turns_per_forward": turns_per_forward(r)}
        for f, r in ((a, left), (b, right))
    }
    print(json.dumps({**sides, "a_minus_b": diffs}, indent=1))


def train_and_eval(
    preset: str,
    out: Path,
    updates: int | None,
    seed: int,
    resume: bool = False,
    settings: dict | None = None,
    split: str = "test",
    draws: int = 3,
) -> tuple[dict, list]:
    from trainer.checkpoint import load_policy
    from trainer.evaluate import evaluate
    from trainer.presets import preset_config
    from trainer.rerun_sink import RerunSink
    from trainer.tracking import FanOut, JsonlSink
    from trainer.train import train

    overrides = {"seed": seed} | ({"num_updates": updates} if updates else {}) | (settings or {})
    config = preset_config(preset, **overrides)
    t = time.perf_counter()
    tracker = FanOut(JsonlSink(out), RerunSink(out, dataset=config.dataset, run_name=preset))
    fps: list[float] = []
    # Resuming continues a benchmark cut short (the minutes and fps are then this leg's only).
    resume = resume and (out / "checkpoints.jsonl").exists()
    result = train(
        config, out, tracker, resume=resume, on_update=lambda u, v: fps.append(v["perf/fps"])
    )
    tracker.close()
    minutes = (time.perf_counter() - t) / 60
    config, policy, ckpt = load_policy(out / "checkpoints" / "best.pt")
    s, records = evaluate(policy, config, split, draws=draws)
    return {
        "preset": preset,
        "settings": settings or {},
        "resumed": bool(resume),
        "minutes": minutes,
        "train_fps_mean": float(np.mean(fps)) if fps else None,
        "frames": result.env_steps,
        "best_update": ckpt["update"],
        "split": split,
        "episodes": s["episodes"],
        "draws": s["draws"],
        "per_draw": s["per_draw"],
        "spl": s["spl"],
        "success": s["sr"],
        "sna": s["sna"],
        **{f"{k}_ci95": s[f"{k}_ci95"] for k in ("sr", "spl", "sna")},
    }, as_dicts(records)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("family", choices=("tiny", "replica"))
    parser.add_argument("--fusions", default="concat,crfn")
    parser.add_argument("--updates", type=int, help="override the presets' num_updates")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/bench-learning")
    parser.add_argument("--json", help="also write the table to this file")
    parser.add_argument(
        "--split",
        choices=("val", "test"),
        default="test",
        help="where the best val checkpoint is scored (SoundSpaces reports test)",
    )
    parser.add_argument("--draws", type=int, default=3, help="evaluation draws, averaged")
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue runs already in --out from their last checkpoint",
    )
    if sys.argv[1:2] == ["paired"]:
        if len(sys.argv) != 4:
            parser.error("usage: bench_learning.py paired A.jsonl B.jsonl")
        return paired_files(sys.argv[2], sys.argv[3])
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a preset field, as `avnav train --set` (repeatable)",
    )
    args = parser.parse_args()
    from trainer.config import ConfigError, parse_set
    from trainer.presets import preset_config

    presets = [f"{args.family}-depth-{fusion}-quick" for fusion in args.fusions.split(",")]
    try:  # a bad --set or fusion fails here, not after the first run's hour of training
        settings = parse_set(args.set)
        for preset in presets:
            preset_config(preset, **settings)
    except (ConfigError, ValueError) as exc:
        parser.error(str(exc))
    rows, records = [], {}  # records: each row's per-episode dicts, by row name
    for preset in presets:
        out = Path(args.out) / f"{preset}-seed{args.seed}"
        row, records[preset] = train_and_eval(
            preset, out, args.updates, args.seed, args.resume, settings, args.split, args.draws
        )
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.family == "replica":
        from trainer.direction_follower import run_direction_follower
        from trainer.sim.agents import run_agent

        t = time.perf_counter()
        records["Random"] = run_agent("random", "replica-like", args.split)
        follower = records["Direction Follower"] = run_direction_follower(
            "replica-like", args.split
        )
        minutes = (time.perf_counter() - t) / 60
        for row in rows:  # the trained rows
            row["minus_direction_follower"] = paired(records[row["preset"]], follower)
            print(
                row["preset"], "- Direction Follower:", json.dumps(row["minus_direction_follower"])
            )
        rows.append({"preset": "Random", **summary(records["Random"])})
        rows.append({"preset": "Direction Follower", **summary(follower), "minutes": minutes})
    for name, recs in records.items():
        write_records(Path(args.out) / "records" / f"{name.replace(' ', '-')}.jsonl", recs)
    print(f"\n{'method':>30}  SPL    SR     SNA   minutes  frames")
    for r in rows:
        print(
            f"{r['preset']:>30}  {100 * r['spl']:5.1f}  {100 * r['success']:5.1f}"
            f"  {100 * r['sna']:5.1f}  {r.get('minutes', 0):6.1f}  {r.get('frames', '')}"
        )
    save({"machine": describe(), "rows": rows}, args.json)


if __name__ == "__main__":
    main()
