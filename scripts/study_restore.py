"""Bring the CRFN reproduction study back on a machine whose disk lost its database.

    export AVNAV_DATABASE_URL=sqlite:////work/study/crfn-quick-v1/experiments.db
    export AVNAV_RUNS=/work/study/crfn-quick-v1/runs
    python scripts/study_restore.py [--dry-run]
    nice avnav worker --max-parallel 1 --exit-when-idle

Imports the shipped bundles of results/crfn-quick-v1/ (in the order their runs were created,
so an empty database gives them back their ids), then queues, in the pre-registered order of
docs/STUDY.md, every run of the study's plan that the database holds no live run for
(finished, running or queued), with the pre-registered settings. Before queueing anything,
each new config is compared field by field with the config of a run the study already has:
only seed, fusion and sounds may differ, so a preset changed since the study began is caught
here and not found in the results.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from backend.bundles import import_bundles  # noqa: E402
from backend.settings import load_settings  # noqa: E402
from backend.store import Store  # noqa: E402
from backend.sweeps import base_config, expand  # noqa: E402

TAG = "study:crfn-quick-v1"
PRESET = "replica-depth-concat-quick"
# The pre-registered settings (docs/STUDY.md, "Order and where it runs": $S).
SETTINGS = {
    "eval_episodes": 500,
    "test_episodes": 1000,
    "test_draws": 3,
    "probe": "shuffle",
    "precision": "fp32",
}
FREE = ("seed", "fusion", "sounds")  # what the runs of the study differ in
LIVE = ("queued", "running", "finished")


def plan() -> list[tuple[str, str, str, int]]:
    """(name, sounds, fusion, seed) of the study's 24 runs, in the order they were queued:
    the gate, the primary interleaved by seed, then the secondary runs."""
    primary = ("concat", "crfn", "crfn-nofc")
    rows = [("gate", "unheard", "concat", 0)]
    rows += [("primary", "unheard", f, 0) for f in primary[1:]]
    rows += [("primary", "unheard", f, s) for s in (1, 2, 3, 4) for f in primary]
    rows += [("heard", "heard", f, s) for s in (0, 1, 2) for f in ("concat", "crfn")]
    rows += [("concat-ln", "unheard", "concat-ln", s) for s in (0, 1, 2)]
    return rows


def missing(runs) -> list[tuple[str, str, str, int]]:
    """The plan's runs that no live run of the study stands for (each run stands for one)."""
    have = [(r.sounds, r.fusion, r.seed) for r in runs if r.status in LIVE]
    todo = []
    for name, sounds, fusion, seed in plan():
        if (sounds, fusion, seed) in have:
            have.remove((sounds, fusion, seed))
        else:
            todo.append((name, sounds, fusion, seed))
    return todo


def config_of(sounds: str, fusion: str, seed: int):
    fields = {**SETTINGS, "sounds": sounds, "fusion": fusion, "seed": seed}
    return expand(base_config(PRESET, fields), {})[0]


def differences(config: dict, reference: dict) -> dict:
    keys = (set(config) | set(reference)) - set(FREE)
    return {k: (reference.get(k), config.get(k)) for k in sorted(keys)
            if reference.get(k) != config.get(k)}  # fmt: skip


def restore(store: Store, bundles: Path, dry_run: bool = False) -> list[int]:
    """Import ``bundles`` and queue the plan's missing runs; the ids queued (none on a dry run)."""
    if not dry_run:
        report = import_bundles(store, bundles)
        print(f"bundles: {len(report.imported)} imported, {len(report.present)} already here")
    runs = [r for r in store.list_runs() if TAG in (r.tags or [])]
    if not runs:
        hint = "run it without --dry-run to import them" if dry_run else "none were there"
        raise SystemExit(f"no run tagged {TAG} in the database; the bundles in {bundles}: {hint}")
    reference = min(runs, key=lambda r: r.id).config
    todo = missing(runs)
    configs = [config_of(sounds, fusion, seed) for _, sounds, fusion, seed in todo]
    for (name, sounds, fusion, seed), c in zip(todo, configs, strict=True):
        diff = differences(c.model_dump(), reference)
        if diff:
            raise SystemExit(
                f"{name} ({fusion}, {sounds}, seed {seed}) would not be the study's run: "
                + ", ".join(f"{k} was {a!r}, now {b!r}" for k, (a, b) in diff.items())
            )
        print(f"{'would queue' if dry_run else 'queue'}: {name} {fusion} {sounds} seed {seed}")
    if dry_run or not todo:
        print(f"{len(runs)} runs of the study here; {len(todo)} to queue")
        return []
    ids = []
    for (name, _, fusion, seed), c in zip(todo, configs, strict=True):
        label = name if name == "gate" else f"{name} fusion={fusion} seed={seed}"
        ids += store.create_runs([c], preset=PRESET, name=label, tags=[TAG])
    print(f"queued runs {ids[0]}-{ids[-1]}; next: `nice avnav worker --max-parallel 1`")
    return ids


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--bundles", type=Path, default=ROOT / "results" / "crfn-quick-v1")
    parser.add_argument("--dry-run", action="store_true", help="say what would be queued")
    args = parser.parse_args()
    restore(Store(load_settings().database_url), args.bundles, args.dry_run)


if __name__ == "__main__":
    main()
