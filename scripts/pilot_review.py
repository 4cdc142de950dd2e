"""The convergence pilot's answers (docs/STUDY-v2.md, "Analysis, fixed now"), from its runs.

    python scripts/pilot_review.py [--bundles results/crfn-v2-pilot] [--json F]
    python scripts/pilot_review.py --database sqlite:////work/study/crfn-v2-pilot/experiments.db

From the shipped bundles (imported into a throwaway SQLite database) or, while the pilot
trains, its own database (read only, by its tag), prints as Markdown:
- per run: fusion, seed, where it is (update of its total), the least-squares slope of its val
  SPL over the registered window (updates 1,200-1,600; points per 100 updates; only once the
  run has passed the window's end), its best val SPL, its test SPL (the best val checkpoint),
  its frames/s and the CPU it trained on;
- per arm: the mean ± SD of the slopes and whether it plateaus (mean < 1 point per 100
  updates), the test SPL's mean and SD; the seed SD pooled over the arms; crfn - concat with
  Welch's 95 % interval and no verdict (three seeds a side cannot give one);
- the pilot's answer: plateau (both arms) or not, and the end seed SD, once all six runs
  are done.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts"))  # study_review's slope

TAG = "study:crfn-v2-pilot"
SOUNDS = "unheard"
ARMS = ("concat", "crfn")
SEEDS = 3
WINDOW = (1200, 1600)  # the registered last quarter, in updates
PLATEAU = 1.0  # points of val SPL per 100 updates


def window_slope(store, run, window=WINDOW) -> float | None:
    """val SPL (points) per 100 updates over the val checks inside ``window``; None until the
    run has trained past its end (a slope over part of it is not the registered one)."""
    from study_review import slope

    return None if run.update < window[1] else slope(store, run, window)


def _cpu(machine: dict | None) -> str:
    if not machine:
        return "—"
    family = machine.get("cpu_family")
    model = machine.get("cpu_model") or "unknown CPU"
    return (
        f"{model} (family {family}, model {machine.get('cpu_model_number')})" if family else model
    )


def review(store, tag: str = TAG) -> dict:
    import numpy as np

    from backend import aggregate, study_plan
    from trainer import stats

    runs = [r for r in store.list_runs() if tag in (r.tags or []) and r.sounds == SOUNDS]
    rows = []
    for run in sorted(runs, key=lambda r: r.id):
        if run.fusion not in ARMS:
            continue
        done = run.status == "finished"
        test = aggregate.run_result(store, run, "test") if done else None
        rows.append({
            "id": run.id, "name": run.name, "fusion": run.fusion, "seed": run.seed,
            "status": run.status, "update": run.update, "num_updates": run.num_updates,
            "slope": window_slope(store, run),
            "best_val_spl": None if run.best_val_spl is None else 100 * run.best_val_spl,
            "test_spl": None if test is None else 100 * test["spl"],
            "fps": study_plan._frames_per_second(store, run), "cpu": _cpu(run.machine),
        })  # fmt: skip
    arms = {}
    for fusion in ARMS:
        mine = [r for r in rows if r["fusion"] == fusion]
        slopes = [r["slope"] for r in mine if r["slope"] is not None]
        scores = [r["test_spl"] for r in mine if r["test_spl"] is not None]
        arms[fusion] = {
            "runs": len(mine),
            "slopes": slopes,
            "slope_mean": float(np.mean(slopes)) if slopes else None,
            "slope_sd": float(np.std(slopes, ddof=1)) if len(slopes) > 1 else None,
            "plateaus": bool(np.mean(slopes) < PLATEAU) if len(slopes) == SEEDS else None,
            "scores": scores,
            "test_mean": float(np.mean(scores)) if scores else None,
            "test_sd": float(np.std(scores, ddof=1)) if len(scores) > 1 else None,
        }
    groups = [a["scores"] for a in arms.values()]
    pooled = stats.pooled_sd(groups) if any(len(g) > 1 for g in groups) else None
    a, b = arms["crfn"]["scores"], arms["concat"]["scores"]
    difference = None
    if len(a) > 1 and len(b) > 1:
        d = stats.welch(a, b).difference
        difference = {"mean": d.mean, "low": d.low, "high": d.high}
    complete = all(len(arm["scores"]) == SEEDS for arm in arms.values())
    plateau = [arm["plateaus"] for arm in arms.values()]
    return {
        "tag": tag,
        "runs": rows,
        "arms": arms,
        "seed_sd": pooled,
        "crfn_minus_concat": difference,
        "answer": {
            "complete": complete,
            "plateau": all(plateau) if None not in plateau else None,
            "seed_sd": pooled if complete else None,
        },
    }


def _f(value, spec=".1f", none="—") -> str:
    return none if value is None else format(value, spec)


def markdown(r: dict) -> str:
    lines = [
        f"Pilot `{r['tag']}`, replica-like {SOUNDS}; val SPL slope over updates "
        f"{WINDOW[0]:,}-{WINDOW[1]:,} in points per 100 updates, SPL in %.",
        "",
        "| run | fusion | seed | update | slope | best val SPL | test SPL | frames/s | CPU |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for run in r["runs"]:
        where = f"{run['update']:,} / {run['num_updates']:,}"
        if run["status"] != "finished":
            where += f" ({run['status']})"
        lines.append(
            f"| {run['id']} {run['name']} | {run['fusion']} | {run['seed']} | {where} | "
            f"{_f(run['slope'], '+.2f')} | {_f(run['best_val_spl'])} | {_f(run['test_spl'])} | "
            f"{_f(run['fps'], '.0f')} | {run['cpu']} |"
        )
    lines += [
        "",
        "| arm | runs | slope mean ± SD | plateaus (mean < 1) | test SPL mean | test SPL SD |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for fusion, arm in r["arms"].items():
        slope = _f(arm["slope_mean"], "+.2f")
        if arm["slope_sd"] is not None:
            slope += f" ± {arm['slope_sd']:.2f}"
        plateaus = {None: "not yet", True: "yes", False: "no"}[arm["plateaus"]]
        lines.append(
            f"| {fusion} | {arm['runs']} | {slope} | {plateaus} | {_f(arm['test_mean'])} | "
            f"{_f(arm['test_sd'])} |"
        )
    d = r["crfn_minus_concat"]
    lines += [
        "",
        f"Seed SD pooled over the arms: {_f(r['seed_sd'], '.2f')} points. crfn - concat: "
        + ("—" if d is None else f"{d['mean']:+.1f} [{d['low']:.1f}, {d['high']:.1f}] (Welch 95 %)")
        + ", no verdict (three seeds a side cannot give one).",
    ]
    answer = r["answer"]
    if answer["complete"] and answer["plateau"] is None:  # e.g. a run without 2 val checks
        lines.append(  # in the window: its slope, and so the rule, cannot be read
            "All runs are scored, but not every run has a slope over the window: plateau "
            f"unknown; the end seed SD is {answer['seed_sd']:.2f} points."
        )
    elif answer["complete"]:
        said = "plateaus" if answer["plateau"] else "does not plateau"
        lines.append(f"**The pilot {said}; the end seed SD is {answer['seed_sd']:.2f} points.**")
    else:
        lines.append("The pilot has not finished: no answer yet.")
    return "\n".join(lines) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--bundles", type=Path, default=ROOT / "results" / "crfn-v2-pilot",
                   help="the pilot's shipped bundles (default: %(default)s)")  # fmt: skip
    p.add_argument("--database", help="read the pilot's own database instead (a URL)")
    p.add_argument("--tag", default=TAG, help="the pilot's tag (default: %(default)s)")
    p.add_argument("--json", help="also write the numbers here")
    args = p.parse_args()
    from backend.store import Store

    if args.database:
        from backend.db import make_engine

        # Its own engine: Store(url) would migrate the schema under the pilot's worker.
        result = review(Store(args.database, engine=make_engine(args.database)), args.tag)
    else:
        if not (args.bundles / "manifest.json").is_file():
            p.error(f"{args.bundles}: no bundles there yet (no manifest.json); see --database")
        from backend.bundles import import_bundles

        with tempfile.TemporaryDirectory() as tmp:
            store = Store(f"sqlite:///{Path(tmp) / 'review.db'}")
            import_bundles(store, args.bundles)
            result = review(store, args.tag)
    print(markdown(result), end="")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
