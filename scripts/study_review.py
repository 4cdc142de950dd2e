"""The numbers of the review of ``crfn-quick-v1`` (docs/STUDY.md, "Review"), recomputed from the
study's shipped bundles: every one the review quotes comes from here.

    python scripts/study_review.py [--bundles results/crfn-quick-v1] [--json F]

Imports the bundles into a throwaway SQLite database, then prints, as Markdown:
- every registered claim with Welch's p (the registered test), the exact permutation test's p
  over the seeds and Mann-Whitney's;
- the power each primary claim had for the paper's effect at its seeds and its measured seed SD
  (Welch at Holm's first step, alpha 0.025, and unadjusted), and the seeds a side 80 % needs;
- each run's val SPL slope over its last 100 updates (a least-squares line through its val
  checks there, points per 100 updates), per arm: mean ± SD and how many rose;
- each arm's test SPL IQM with its exact bootstrap interval;
- each run's success with vision blanked as a share of its success with both inputs.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TAG = "study:crfn-quick-v1"
# The registered claims: (sounds, A, B, the paper's difference in SPL points or None).
CLAIMS = [
    ("unheard", "crfn", "concat", 6.9),  # primary (1): Table 1, Replica unheard
    ("unheard", "crfn", "crfn-nofc", 7.6),  # primary (2): the w/o fusion controller row
    ("heard", "crfn", "concat", 2.3),  # secondary: heard
    ("unheard", "crfn", "concat-ln", None),  # secondary: the normalisation control
]
LAST_UPDATES = 100


def slope(store, run, window: tuple[float, float] | None = None) -> float | None:
    """val SPL (points) per 100 updates, a least-squares line through the run's val checks
    over its last LAST_UPDATES updates, or inside ``window`` (first, last update)."""
    import numpy as np

    from backend import queries

    s = queries.series(store, run.id, "val/spl", "update", max_points=100_000)
    x, y = np.asarray(s["x"], float), 100 * np.asarray(s["y"], float)
    if window is not None:
        keep = (x >= window[0]) & (x <= window[1])
    else:
        keep = x >= x.max() - LAST_UPDATES if x.size else x
    if keep.sum() < 2:
        return None
    return float(100 * np.polyfit(x[keep], y[keep], 1)[0])


def review(store) -> dict:
    import numpy as np

    from backend import aggregate
    from backend.study import Claim, family, study_runs
    from trainer import stats

    out: dict = {"claims": [], "slopes": {}, "iqm": {}, "vision_share": {}}
    for sounds, a, b, paper in CLAIMS:
        runs = study_runs(store, TAG, sounds)
        (r,) = family(store, runs, [Claim(a, b)])
        sd = stats.pooled_sd([r["a_runs"], r["b_runs"]])
        row = {
            "sounds": sounds, "claim": f"{a} - {b}", "difference": r["difference"],
            "n_a": r["n_a"], "n_b": r["n_b"], "p_welch": r["p"],
            "p_permutation": r["p_permutation"], "relabellings": r["permutation"]["relabellings"],
            "p_mann_whitney": r["p_mann_whitney"], "seed_sd": sd, "paper": paper,
            "df": stats.welch(r["a_runs"], r["b_runs"]).df,
            "sd_a": float(np.std(r["a_runs"], ddof=1)), "sd_b": float(np.std(r["b_runs"], ddof=1)),
            "pairs": [q["difference"]["mean"] for q in r["pairs"]],
        }  # fmt: skip
        if paper is not None:
            row["power_holm"] = stats.welch_power(paper, sd, r["n_a"], r["n_b"], alpha=0.025)
            row["power"] = stats.welch_power(paper, sd, r["n_a"], r["n_b"], alpha=0.05)
            row["seeds_needed"] = stats.seeds_needed(paper, sd, alpha=0.05)
            row["seeds_needed_holm"] = stats.seeds_needed(paper, sd, alpha=0.025)
        out["claims"].append(row)
    for sounds in ("unheard", "heard"):
        for fusion, runs in sorted(study_runs(store, TAG, sounds).items()):
            arm = f"{fusion} ({sounds})"
            slopes = [slope(store, run) for run in runs]
            slopes = [s for s in slopes if s is not None]
            out["slopes"][arm] = {
                "per_run": slopes,
                "mean": float(np.mean(slopes)),
                "sd": float(np.std(slopes, ddof=1)) if len(slopes) > 1 else None,
                "rising": sum(s > 0 for s in slopes),
            }
            scores = [100 * aggregate.run_result(store, run, "test")["spl"] for run in runs]
            iqm = stats.stratified_bootstrap([scores])
            out["iqm"][arm] = {"iqm": iqm.mean, "low": iqm.low, "high": iqm.high}
            shares = []
            for run in runs:
                both = aggregate.run_result(store, run, "test")["success"]
                blind = aggregate.run_result(store, run, "test", "visual")
                if blind is not None and both:
                    shares.append(blind["success"] / both)
            if shares:
                out["vision_share"][arm] = {"per_run": shares, "low": min(shares),
                                            "high": max(shares),
                                            "mean": float(np.mean(shares))}  # fmt: skip
    return out


def markdown(r: dict) -> str:
    lines = [
        "| claim (sounds) | difference [95 % CI] | seeds | Welch p (df) | permutation p | "
        "Mann-Whitney p | seed SD: pooled (A, B) | same-seed paired differences |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for c in r["claims"]:
        d = c["difference"]
        lines.append(
            f"| {c['claim']} ({c['sounds']}) | {d['mean']:+.1f} [{d['low']:.1f}, {d['high']:.1f}]"
            f" | {c['n_a']} vs {c['n_b']} | {c['p_welch']:.3g} ({c['df']:.1f}) | "
            f"{c['p_permutation']:.3g} (of {c['relabellings']}) | {c['p_mann_whitney']:.3g} | "
            f"{c['seed_sd']:.1f} ({c['sd_a']:.1f}, {c['sd_b']:.1f}) | "
            + ", ".join(f"{d:+.1f}" for d in c["pairs"])
            + " |"
        )
    lines += ["", "| claim | paper's effect | power (alpha 0.025 / 0.05) | seeds a side for 80 % "
              "(0.025 / 0.05) |", "| --- | --- | --- | --- |"]  # fmt: skip
    for c in r["claims"]:
        if c["paper"] is None:
            continue
        lines.append(
            f"| {c['claim']} ({c['sounds']}) | {c['paper']:+.1f} | {c['power_holm']:.2f} / "
            f"{c['power']:.2f} | {c['seeds_needed_holm']} / {c['seeds_needed']} |"
        )
    lines += ["", "| arm | val SPL slope, last 100 updates (points per 100) | rising | "
              "test SPL IQM [exact 95 %] | SR without vision / with both |",
              "| --- | --- | --- | --- | --- |"]  # fmt: skip
    for arm, s in r["slopes"].items():
        q, v = r["iqm"][arm], r["vision_share"].get(arm)
        sd = "" if s["sd"] is None else f" ± {s['sd']:.1f}"
        share = "—" if v is None else f"{v['mean']:.2f} ({v['low']:.2f}-{v['high']:.2f})"
        lines.append(
            f"| {arm} | {s['mean']:+.1f}{sd} | {s['rising']} of {len(s['per_run'])} | "
            f"{q['iqm']:.1f} [{q['low']:.1f}, {q['high']:.1f}] | {share} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--bundles", type=Path, default=ROOT / "results" / "crfn-quick-v1")
    p.add_argument("--json", help="also write the numbers here")
    args = p.parse_args()
    from backend.bundles import import_bundles
    from backend.store import Store

    with tempfile.TemporaryDirectory() as tmp:
        store = Store(f"sqlite:///{Path(tmp) / 'review.db'}")
        import_bundles(store, args.bundles)
        result = review(store)
    print(markdown(result), end="")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
