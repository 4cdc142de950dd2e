"""Does training learn? CRFN and the SoundSpaces baseline against the heuristic rows.

    python benchmarks/bench_learning.py tiny      # tiny heard: both should reach val SR >= 0.8
    python benchmarks/bench_learning.py replica   # replica-like heard: quick presets vs Random, DF

Each run trains a ``*-quick`` preset in ``runs/bench-learning/`` (``--updates`` overrides its
length), then evaluates the best-val checkpoint on all 500 fixed val episodes (sampled actions,
as SoundSpaces). ``replica`` also plays the Random agent and a trained Direction Follower on the
same episodes. Prints a table and, with ``--json``, writes it. Wall-clock minutes and frames are
reported per run (this is a 2-core benchmark; results go to docs/BENCHMARKS.md).

Every row's per-episode records go to ``<out>/records/<row>.jsonl``, so another checkpoint
(``avnav eval --records``) can be paired against the same Direction Follower run with
``python benchmarks/bench_learning.py paired A.jsonl B.jsonl``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np


def summary(infos) -> dict[str, float]:
    return {k: float(np.mean([i[k] for i in infos])) for k in ("spl", "success", "sna")}


def paired(records, infos) -> dict[str, dict[str, float]]:
    """Per-episode differences agent - heuristic on the same episodes: mean and 95 % interval."""
    other = {str(i["episode_id"]): i for i in infos}
    out = {}
    for key in ("spl", "success", "sna"):
        d = np.array([getattr(r, key) - other[r.episode_id][key] for r in records])
        out[key] = {"diff": float(d.mean()), "ci95": float(1.96 * d.std(ddof=1) / np.sqrt(len(d)))}
    return out


def write_records(path: Path, rows) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    dicts = [r if isinstance(r, dict) else r.to_dict() for r in rows]
    # The heuristics' infos hold numpy scalars: ``.item()`` turns them into Python numbers.
    lines = [
        json.dumps({k: v for k, v in d.items() if k != "trajectory"}, default=lambda x: x.item())
        for d in dicts
    ]
    path.write_text("".join(line + "\n" for line in lines))


def paired_files(a: str, b: str) -> None:
    """Print the paired differences A - B of two per-episode record files."""
    from types import SimpleNamespace

    left, right = ([json.loads(line) for line in Path(f).read_text().splitlines()] for f in (a, b))
    by_id = {str(r["episode_id"]): r for r in right}
    for r in left:  # pairing only means something on the same episodes
        other = by_id.get(str(r["episode_id"]))
        if other is None or other["scene_id"] != r["scene_id"]:
            sys.exit(
                f"{b} has no episode {r['episode_id']} in {r['scene_id']} (is it from {a}'s split?)"
            )
    recs = [SimpleNamespace(**{**r, "episode_id": str(r["episode_id"])}) for r in left]
    out = {"a": summary(left), "b": summary(right), "a_minus_b": paired(recs, right)}
    print(json.dumps(out, indent=1))


def train_and_eval(
    preset: str,
    out: Path,
    updates: int | None,
    seed: int,
    resume: bool = False,
    settings: dict | None = None,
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
    last = {}
    # Resuming continues a benchmark cut short (the minutes are then this leg's only).
    resume = resume and (out / "checkpoints.jsonl").exists()
    result = train(
        config, out, tracker, resume=resume, on_update=lambda u, v: last.update(v, update=u)
    )
    tracker.close()
    minutes = (time.perf_counter() - t) / 60
    config, policy, ckpt = load_policy(out / "checkpoints" / "best.pt")
    s, records = evaluate(policy, config, "val", seed=seed)
    return {
        "preset": preset,
        "resumed": bool(resume),
        "minutes": minutes,
        "frames": result.env_steps,
        "best_update": ckpt["update"],
        "spl": s["spl"],
        "success": s["sr"],
        "sna": s["sna"],
        **{f"{k}_ci95": s[f"{k}_ci95"] for k in ("sr", "spl", "sna")},
    }, records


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
    rows, records = [], []
    for preset in presets:
        out = Path(args.out) / f"{preset}-seed{args.seed}"
        row, recs = train_and_eval(preset, out, args.updates, args.seed, args.resume, settings)
        row["settings"] = settings
        rows.append(row)
        records.append(recs)
        print(json.dumps(rows[-1]), flush=True)
    if args.family == "replica":
        from trainer.heuristics import run_direction_follower
        from trainer.sim.agents import run_agent

        t = time.perf_counter()
        random_infos = run_agent("random", "replica-like", "val")
        rows.append({"preset": "Random", **summary(random_infos)})
        follower = run_direction_follower("replica-like", "val")
        minutes = (time.perf_counter() - t) / 60
        rows.append({"preset": "Direction Follower", **summary(follower), "minutes": minutes})
        records += [random_infos, follower]
        for row, recs in zip(rows, records[:-2], strict=False):  # the trained rows
            row["minus_direction_follower"] = paired(recs, follower)
            print(
                row["preset"], "- Direction Follower:", json.dumps(row["minus_direction_follower"])
            )
    for row, recs in zip(rows, records, strict=True):
        write_records(Path(args.out) / "records" / f"{row['preset'].replace(' ', '-')}.jsonl", recs)
    print(f"\n{'method':>30}  SPL    SR     SNA   minutes  frames")
    for r in rows:
        print(
            f"{r['preset']:>30}  {100 * r['spl']:5.1f}  {100 * r['success']:5.1f}"
            f"  {100 * r['sna']:5.1f}  {r.get('minutes', 0):6.1f}  {r.get('frames', '')}"
        )
    if args.json:
        Path(args.json).write_text(
            json.dumps({"cpu_count": os.cpu_count(), "rows": rows}, indent=2)
        )


if __name__ == "__main__":
    main()
