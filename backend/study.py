"""A study's verdicts: claims "A − B" between fusions, tested together as one Holm family.

Each claim is tested as ``GET /api/compare`` tests it (paired on the test episodes all runs
share, Welch over seeds, TOST within the margin); Holm's step-down then adjusts the family's p
values, and separately its TOST p values, so that the family's error stays at alpha. The verdict
words are the pre-registered rule of docs/STUDY.md:

* *better* / *worse*: the Holm-adjusted p < alpha, by the sign of the difference;
* *equivalent*: otherwise, the Holm-adjusted TOST p < alpha (the difference lies within ±margin);
* *inconclusive*: neither (the interval is reported either way).

``sensitivity_rows`` says what such a family can find at all: with the seeds' spread, the smallest
difference each claim's Welch test finds with 80 % power, and, for planning, the same with more
seeds or the seeds a given difference needs. An "inconclusive" verdict means little on its own
when that difference is larger than any effect one expects.
"""

from __future__ import annotations

from dataclasses import dataclass

from trainer import stats

from . import aggregate
from .models import Run
from .store import Store


@dataclass(frozen=True)
class Claim:
    a: str  # fusion of the A group (e.g. crfn)
    b: str  # fusion of the B group (e.g. concat)

    @classmethod
    def parse(cls, text: str) -> Claim:
        a, sep, b = text.partition(":")
        if not sep or not a or not b:
            raise ValueError(f"claim {text!r}: write it as A:B with two fusions, e.g. crfn:concat")
        return cls(a, b)

    def __str__(self) -> str:
        return f"{self.a} − {self.b}"


def verdict(difference: float, p: float, p_equivalence: float, alpha: float) -> str:
    if p < alpha:
        return "better" if difference > 0 else "worse"
    if p_equivalence < alpha:
        return "equivalent"
    return "inconclusive"


def study_runs(store: Store, tag: str, sounds: str) -> dict[str, list[Run]]:
    """The finished, not archived runs with ``tag`` on ``sounds``, by fusion (run id order)."""
    by_fusion: dict[str, list[Run]] = {}
    for run in store.list_runs("finished"):
        if tag in (run.tags or []) and run.sounds == sounds and run.archived_at is None:
            by_fusion.setdefault(run.fusion, []).append(run)
    return by_fusion


def family(
    store: Store,
    runs: dict[str, list[Run]],
    claims: list[Claim],
    metric: str = "spl",
    split: str = "test",
    margin: float = 2.0,
    alpha: float = stats.ALPHA,
) -> list[dict]:
    """Every claim's comparison (``aggregate.compare``'s answer) with its Holm-adjusted p values
    and the verdict; the claims form one family."""
    if not claims:
        raise ValueError("claims: give at least one, e.g. crfn:concat")
    results = []
    for claim in claims:
        for fusion in (claim.a, claim.b):
            if not runs.get(fusion):
                have = ", ".join(f"{f} ({len(r)})" for f, r in runs.items()) or "none"
                raise ValueError(f"claim {claim}: no finished {fusion} runs (runs: {have})")
        results.append(
            aggregate.compare(store, runs[claim.a], runs[claim.b], metric, split, margin)
        )
    p_holm = stats.holm([r["p"] for r in results])
    p_eq_holm = stats.holm([r["p_equivalence"] for r in results])
    out = []
    for claim, r, p, p_eq in zip(claims, results, p_holm, p_eq_holm, strict=True):
        r = dict(r, claim=str(claim), p_holm=p, p_equivalence_holm=p_eq, alpha=alpha)
        r["verdict_word"] = verdict(r["difference"]["mean"], p, p_eq, alpha)
        out.append(r)
    return out


def sensitivity_rows(
    results: list[dict], plan_seeds: int | None = None, plan_effect: float | None = None
) -> list[dict]:
    """Per claim of a family: the seeds' SD pooled over its two groups (points), and the true
    difference Welch's test finds with 80 % power at alpha / (claims), Holm's first step (so
    the difference is a conservative, upper figure for the family), with the seeds it has and,
    if given, with ``plan_seeds`` a side; the seeds a side ``plan_effect`` points would need
    (None: more than stats.MOST_SEEDS). Both groups are taken to spread alike (the pooled SD);
    with unequal spreads the power is lower."""
    alpha = results[0]["alpha"] / len(results) if results else stats.ALPHA
    out = []
    for r in results:
        n_a, n_b = len(r["a_runs"]), len(r["b_runs"])
        row = dict(
            claim=r["claim"],
            label=f"{r['a']['label']} − {r['b']['label']}",
            metric=r["metric"],
            alpha=alpha,
            power=stats.POWER,
            n_a=n_a,
            n_b=n_b,
            seed_sd=None,
            detectable=None,
            plan_seeds=plan_seeds,
            detectable_planned=None,
            plan_effect=plan_effect,
            seeds_needed=None,
        )
        sd, row["detectable"] = stats.sensitivity(r["a_runs"], r["b_runs"], alpha)
        if sd is not None:
            row["seed_sd"] = sd
            if plan_seeds:
                row["detectable_planned"] = stats.detectable_difference(
                    sd, plan_seeds, plan_seeds, alpha=alpha
                )
            if plan_effect:
                row["seeds_needed"] = stats.seeds_needed(plan_effect, sd, alpha=alpha)
        out.append(row)
    return out


def sensitivity_markdown(rows: list[dict]) -> str:
    """The sensitivity rows as a Markdown table, under the verdicts (the plan's columns only
    when it was asked for)."""
    if not rows:
        return ""
    first = rows[0]
    power = f"{100 * first['power']:.0f} % power (α = {first['alpha']:.3g})"
    head = ["claim", "seed SD, pooled (points)", "seeds", f"found with {power}"]
    if first["plan_seeds"]:
        head.append(f"with {first['plan_seeds']} seeds a side")
    if first["plan_effect"]:
        head.append(f"seeds a side for {first['plan_effect']:g} points")

    def points(v):
        return "—" if v is None else f"≥ {v:.1f} points"

    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows:
        if r["seed_sd"] is not None:
            sd = f"{r['seed_sd']:.1f}"
        else:
            sd = "— (needs 2 seeds a side)" if min(r["n_a"], r["n_b"]) < 2 else "— (no spread)"
        cells = [f"{r['label']} ({r['metric'].upper()})", sd, f"{r['n_a']} vs {r['n_b']}"]
        cells.append(points(r["detectable"]))
        if first["plan_seeds"]:
            cells.append(points(r["detectable_planned"]))
        if first["plan_effect"]:
            needed = r["seeds_needed"] or f"over {stats.MOST_SEEDS:,}"
            cells.append("—" if r["seed_sd"] is None else str(needed))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def markdown(results: list[dict]) -> str:
    """The family as a Markdown table (the form docs/STUDY.md reports it in)."""
    lines = [
        "| claim | difference [95 % CI] (points) | seeds | episodes | p | p, Holm | "
        "permutation p | Mann-Whitney p | TOST p | TOST p, Holm | verdict |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]

    def p(value) -> str:
        return "—" if value is None else f"{value:.3g}"

    for r in results:
        d = r["difference"]
        lines.append(
            f"| {r['a']['label']} − {r['b']['label']} ({r['split']} {r['metric'].upper()}) "
            f"| {d['mean']:+.1f} [{d['low']:.1f}, {d['high']:.1f}] | {r['n_a']} vs {r['n_b']} "
            f"| {r['episodes']} | {r['p']:.3g} | {r['p_holm']:.3g} "
            f"| {p(r.get('p_permutation'))} | {p(r.get('p_mann_whitney'))} "
            f"| {r['p_equivalence']:.3g} | {r['p_equivalence_holm']:.3g} "
            f"| **{r['verdict_word']}** |"
        )
    return "\n".join(lines) + "\n"
