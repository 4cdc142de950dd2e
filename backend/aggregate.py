"""Seed aggregation: curves grouped by config minus seed, and the paper's results table.

A *group* is every run whose config is the same once the seed (and the knobs that change speed,
not results) are left out. Curves are averaged, at each step where the group's runs were
measured, over the runs measured there, so runs of unequal length are fine: the band narrows to
the runs still present and ``n`` says how many there are at each step.
"""

from __future__ import annotations

import copy
import json
import math
import threading
import warnings
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from trainer import stats
from trainer.config import sim_version_of
from trainer.fusions import FUSIONS

from .models import Run
from .store import SCORE_COLUMNS, Store

# Fields that do not change what is learned (or that aggregation is over).
# Evaluation never touches training's random state, so how often val is checked, how many test
# draws are played and whether the probe runs do not change what is learned either.
# An imported run's x_axis (docs/TRACKING.md) says how its curves' steps were found (a seed
# whose checkpoints do not say their step), not what it learned.
NOT_IN_GROUP = ("seed", "torch_threads", "device", "cpus", "gpus", "checkpoint_interval",
                "keep_checkpoints", "train_episode_log_interval", "eval_interval", "test_draws",
                "probe", "x_axis")  # fmt: skip
BANDS = {
    "std": "mean ± 1 standard deviation over seeds",
    "ci95": "mean ± 95 % confidence interval over seeds (Student t)",
}
METRICS = ("spl", "success", "sna")
# Metrics that are fractions by definition (an episode's SPL, success, SNA lie in [0, 1], and so
# does their mean): a band over few seeds can reach past that range (2 seeds: t = 12.7), where
# no run can be; it is cut at the range, as the interval's part that can hold the mean. Not a
# series with values outside it (one logged in percent, say): that is no fraction.
FRACTIONS = {"spl", "sr", "success", "sna", "softspl", "clip_fraction"}


@dataclass
class Group:
    key: str  # canonical JSON of the config without NOT_IN_GROUP
    label: str
    runs: list[Run] = field(default_factory=list)


def group_config(config: dict, ignore: tuple[str, ...] = ()) -> dict:
    return {k: v for k, v in config.items() if k not in NOT_IN_GROUP + ignore}


def method_label(config: dict) -> str:
    """How the paper names a method: the fusion, CRFN's beta_init, single-modality agents. A
    config from elsewhere without a fusion is named by its ``method`` (or says it has none):
    every config of ours has one."""
    if "fusion" not in config and "num_updates" not in config:
        return str(config.get("method") or "unnamed method")[:100]
    fusion = config.get("fusion", "concat")
    if not config.get("audio", True):
        name = f"{config.get('visual', 'depth')} only"
    elif config.get("visual") == "none":
        name = "audio only"
    else:
        name = FUSIONS[fusion].method_label(config) if fusion in FUSIONS else fusion
    return name


def learns_betas(config: dict) -> bool:
    """Whether the run logs beta_v / beta_a: its fusion's row says so, and it has both senses
    (a one-sense agent has no fusion; method_label names it by its sense)."""
    spec = FUSIONS.get(config.get("fusion", "concat"))
    both = config.get("audio", True) and config.get("visual") != "none"
    return bool(spec and spec.learns_betas and both)


def groups(runs: list[Run], ignore: tuple[str, ...] = ()) -> list[Group]:
    """Runs grouped by config minus seed (and ``ignore``), labelled by what tells them apart."""
    by_key: dict[str, Group] = {}
    for run in runs:
        cfg = group_config(run.config, ignore)
        key = json.dumps(cfg, sort_keys=True, default=str)
        if key not in by_key:
            by_key[key] = Group(key, method_label(cfg))
        by_key[key].runs.append(run)
    out = list(by_key.values())
    # Two groups with the same method label differ in something else: name it.
    labels = [g.label for g in out]  # as given, before any is extended below
    for g, label in zip(out, labels, strict=True):
        if labels.count(label) > 1:
            mine = json.loads(g.key)
            others = [
                json.loads(o.key)
                for o, other in zip(out, labels, strict=True)
                if o is not g and other == label
            ]
            diff = sorted(k for k in mine if any(o.get(k) != mine[k] for o in others))
            g.label += " (" + ", ".join(f"{k}={mine[k]}" for k in diff[:3]) + ")"
    return out


def run_labels(runs: list[Run]) -> dict[int, str]:
    """A label per run, as the compare page names per-run curves: its group's label (as the
    grouped curves and tables name it), then its seed and id when there is more than one run."""
    out = {}
    for g in groups(runs):
        for run in g.runs:
            out[run.id] = g.label if len(runs) == 1 else f"{g.label} · seed {run.seed} · #{run.id}"
    return out


GRIDS = ("measured", "interpolated")


def curves(
    store: Store, runs: list[Run], key: str, axis: str = "update", band: str = "std",
    points: int = 200, grid: str = "measured",
) -> dict:  # fmt: skip
    """Per group: the mean of ``key`` over its runs with the band (cut at [0, 1] for a
    fraction such as SPL) and ``n``, the runs it is over, at each step.

    ``grid="measured"`` (the default, what the Compare page and every export show): only the
    steps where at least one of the group's runs was measured, each mean over the runs measured
    at that very step, so every number was measured. ``"interpolated"``: ``points`` steps
    spread evenly over the group's range, each run interpolated there (never past its end).
    Each group also carries ``series``, its runs' measured points (``run``, ``x``, ``y``), which
    the exports write (the API's answer leaves them out)."""
    if band not in BANDS:
        raise ValueError(f"band: {band!r} is not one of {', '.join(BANDS)}")
    if grid not in GRIDS:
        raise ValueError(f"grid: {grid!r} is not one of {', '.join(GRIDS)}")
    out, cut = [], False
    for g in groups(runs):
        series = []
        for run in g.runs:
            rows = store.series(run.id, key)
            if rows:
                x = np.array([r[0] if axis == "update" else r[1] for r in rows], dtype=np.float64)
                series.append((run.id, x, np.array([r[2] for r in rows], dtype=np.float64)))
        if not series:
            continue
        if grid == "measured":
            steps = np.unique(np.concatenate([s[1] for s in series]))
            values = np.full((len(series), len(steps)), np.nan)
            for i, (_, x, y) in enumerate(series):
                values[i, np.searchsorted(steps, x)] = y
        else:
            lo = min(s[1][0] for s in series)
            hi = max(s[1][-1] for s in series)
            steps = np.unique(np.linspace(lo, hi, points).round())
            values = np.full((len(series), len(steps)), np.nan)
            for i, (_, x, y) in enumerate(series):
                inside = (steps >= x[0]) & (steps <= x[-1])  # no extrapolation past a run's end
                values[i, inside] = np.interp(steps[inside], x, y)
        n = np.sum(~np.isnan(values), axis=0)
        with warnings.catch_warnings():  # a step no run reached: NaN, sent as null
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(values, axis=0)
        half = stats.column_halfwidths(values, band)
        lower, upper = mean - half, mean + half
        if is_fraction(key) and np.nanmin(values) >= 0 and np.nanmax(values) <= 1:
            lower, upper, cut = np.clip(lower, 0.0, 1.0), np.clip(upper, 0.0, 1.0), True
        out.append(
            {
                "label": g.label,
                "runs": [s[0] for s in series],
                "x": steps.tolist(),
                "mean": _nulls(mean),
                "lower": _nulls(lower),
                "upper": _nulls(upper),
                "n": n.tolist(),
                "series": [
                    {"run": run_id, "x": x.tolist(), "y": _nulls(y)} for run_id, x, y in series
                ],
            }
        )
    meaning = BANDS[band] + (", cut at [0, 1]" if cut else "")
    return {
        "key": key, "axis": axis, "band": band, "band_meaning": meaning, "grid": grid,
        "groups": out,
    }  # fmt: skip


def is_fraction(key: str) -> bool:
    return key.rpartition("/")[2] in FRACTIONS


def _nulls(values: np.ndarray) -> list[float | None]:
    """Floats for JSON: a step no run reached (a gap between runs' ranges) is null, not NaN."""
    return [float(v) if math.isfinite(v) else None for v in values]


COMPARE_METRICS = {"spl": "spl", "sr": "success", "sna": "sna", "softspl": "softspl"}


def _episode_means(episodes, metrics) -> dict[str, dict[str, float]]:
    """Per metric, each episode's value averaged over its evaluation draws."""
    values: dict[str, dict[str, list[float]]] = {m: {} for m in metrics}
    # By column (store.eval_scores' rows, SCORE_COLUMNS in order): a column is one C-level
    # transpose away, where reading each row's attributes took most of a results table's time.
    columns = dict(zip(SCORE_COLUMNS, zip(*episodes, strict=True), strict=False))
    ids = columns.get("episode_id", ())
    for m in metrics:
        into = values[m]
        for episode, v in zip(ids, columns.get(m, ()), strict=True):
            if v is not None:  # a run trained elsewhere may not have measured it (SNA, ...)
                into.setdefault(episode, []).append(v)
    # sum / len, not np.mean: the same float for a few draws (numpy sums fewer than 8 values in
    # order too), at a tenth of the cost over a study's 9,000 records a run.
    return {m: {k: sum(v) / len(v) for k, v in d.items()} for m, d in values.items()}


def _mean(values) -> float:
    values = list(values)
    return float(np.mean(values)) if values else math.nan


def run_result(
    store: Store,
    run: Run,
    split: str,
    blank: str | None = None,
    blank_mode: str | None = None,
) -> dict | None:
    """A run's score on ``split``: its latest checkpoint evaluated there (for test, the best
    val checkpoint), each episode's value averaged over the evaluation draws.

    ``blank`` / ``blank_mode`` select a modality probe (None: the normal evaluation; a probe
    without a mode takes whichever mode was stored, the newest checkpoint first).
    """
    return run_results(store, [run], split, blank, blank_mode)[0]


def run_results(
    store: Store,
    runs: list[Run],
    split: str,
    blank: str | None = None,
    blank_mode: str | None = None,
    stamps: dict[int, tuple[int, int]] | None = None,
) -> list[dict | None]:
    """``run_result`` of each run, computed once per state of its episodes: a run's scores
    change only when episodes are added (or deleted), so each is kept until its episode stamp
    moves. A study's Compare page asks for 24 runs' results in several requests (the run
    batch, Table 1, the two probes, the verdicts), each ~0.1 s a run to compute."""
    stamps = stamps or store.episode_stamps([r.id for r in runs])
    out = []
    for run in runs:
        key = (store.url, _identity(run), split, blank, blank_mode)
        with _RESULTS_LOCK:
            kept = _RESULTS.get(key)
            if kept is not None and kept[0] == stamps[run.id]:
                _RESULTS.move_to_end(key)
                out.append(dict(kept[1]) if kept[1] else None)
                continue
        result = _run_result(store, run, split, blank, blank_mode)
        with _RESULTS_LOCK:
            _RESULTS[key] = (stamps[run.id], result)
            while len(_RESULTS) > MOST_KEPT_RESULTS:
                _RESULTS.popitem(last=False)
        out.append(dict(result) if result else None)
    return out


WARM_RUNS = 160  # the newest finished runs warm() scores: x 3 evaluations, within MOST_KEPT_RESULTS


def warm(store: Store, closing=None) -> int:
    """Score the newest finished runs once, on test and both probes, as a server starts: Table 1,
    the probe tables and the verdicts then read them from the kept results, so the first
    Compare of a study after a restart is as quick as the next (24 runs: ~10 s of work its
    first visitor would otherwise wait for). Returns how many results it computed; stops early
    when ``closing`` (a threading.Event) is set."""
    runs = store.list_runs(status="finished")[-WARM_RUNS:]
    done = 0
    for blank in (None, "audio", "visual"):
        for run in runs:
            if closing is not None and closing.is_set():
                return done
            run_results(store, [run], "test", blank)
            done += 1
    return done


def _identity(run: Run) -> tuple:
    """A run as kept results know it: a run deleted and its id given to a new one is another
    (created_at), and a resumed one may have dropped episodes past its checkpoint (status)."""
    return (run.id, str(run.created_at), run.status)


MOST_KEPT_RESULTS = 512  # run results kept (a few hundred kB each: per-episode means)
_RESULTS: OrderedDict = OrderedDict()
_RESULTS_LOCK = threading.Lock()


def _run_result(store: Store, run: Run, split: str, blank: str | None, blank_mode: str | None):
    episodes = store.eval_scores(run.id, split, blank, blank_mode)
    if not episodes:
        return None
    # The latest numbered checkpoint; None where the run numbered none (a script that logs
    # episodes without ``checkpoint=``): said so, not passed off as update 0.
    numbered = [e.checkpoint_update for e in episodes if e.checkpoint_update is not None]
    last = max(numbered) if numbered else None
    chosen = [e for e in episodes if e.checkpoint_update == last]
    means = _episode_means(chosen, COMPARE_METRICS.values())
    return {
        "run": run.id,
        "seed": run.config.get("seed", 0),
        "checkpoint": last,
        "episodes": len(means["spl"]),
        "draws": len({e.draw for e in chosen}),
        "blank_mode": chosen[0].blank_mode,
        # None: not measured on these episodes (a run trained elsewhere without SNA, say)
        **{
            m: _mean(means[m].values()) if len(means[m]) == len(means["spl"]) else None
            for m in METRICS
        },  # fmt: skip
        "_per_episode": means,
    }


def evaluations(store: Store, run: Run, split: str = "val") -> list[dict]:
    """Every checkpoint's evaluation on ``split`` (the paper's numbers, in %): per metric the
    mean over episodes (each averaged over its draws) with its 95 % Student-t interval over
    episodes, clipped to [0, 100]; modality probes left out. In checkpoint order. Episodes
    logged without a checkpoint (a script's) are a row of their own at the update they were
    logged at (``checkpoint`` null): the panel's chart needs a number, and that one is the
    run's own, not a made-up 0; they are never averaged with a numbered checkpoint's."""
    by_checkpoint: dict[tuple[int, bool], list] = {}  # (update, unnumbered) -> episodes
    for e in store.eval_scores(run.id, split):
        numbered = e.checkpoint_update is not None
        key = (e.checkpoint_update if numbered else e.update, not numbered)
        by_checkpoint.setdefault(key, []).append(e)
    out = []
    for (update, unnumbered), episodes in sorted(by_checkpoint.items()):
        means = _episode_means(episodes, METRICS)
        row: dict = {"update": update, "checkpoint": None if unnumbered else update}
        row["episodes"] = len(means["spl"])
        row["draws"] = len({e.draw for e in episodes})
        for m in METRICS:
            if not means[m]:  # not measured (a run trained elsewhere)
                row.update({m: None, f"{m}_low": None, f"{m}_high": None})
                continue
            interval = stats.t_interval([100 * v for v in means[m].values()], "episodes")
            # A proportion's t interval can reach past 0 or 100 %, where no run can: clipped.
            row.update({m: interval.mean, f"{m}_low": max(0.0, interval.low),
                        f"{m}_high": min(100.0, interval.high)})  # fmt: skip
        out.append(row)
    return out


def run_summary(store: Store, run: Run) -> dict | None:
    """A run's result for its page: the test evaluation of its best val checkpoint (SPL / SR /
    SNA in %, each with its 95 % interval over episodes), or None before it has one."""
    result = run_result(store, run, "test")
    if result is None:
        return None
    one = cell([result])  # a cell of one run: its interval over episodes
    return {
        "split": "test",
        **{k: result[k] for k in ("checkpoint", "episodes", "draws")},
        **{k: one[k] for m in METRICS for k in (m, f"{m}_ci95")},
    }


def cell(results: list[dict]) -> dict:
    """One table cell (in %): the mean over seeds with its Student-t 95 % interval, or with a
    single run the interval over its episodes, said so in ``over`` and ``note``; with several
    runs also the interquartile mean and its bootstrap interval over runs."""
    out: dict = {
        "n": len(results),
        "episodes": sorted({r["episodes"] for r in results}),
        "checkpoints": [r["checkpoint"] for r in results],
        "draws": sorted({r["draws"] for r in results}),
        "runs": [r["run"] for r in results],
        "over": "seeds" if len(results) > 1 else "episodes",
        "note": None if len(results) > 1 else "1 seed: interval over episodes",
    }
    for m in METRICS:
        if any(r[m] is None for r in results):  # a run that did not measure it: no number
            out[m] = out[f"{m}_ci95"] = None
            continue
        if len(results) > 1:
            interval = stats.t_interval([r[m] for r in results], over="seeds")
            robust = stats.stratified_bootstrap([[100 * r[m] for r in results]])
            out[f"{m}_iqm"], out[f"{m}_iqm_low"], out[f"{m}_iqm_high"] = (
                robust.mean,
                robust.low,
                robust.high,
            )
        else:
            interval = stats.t_interval(list(results[0]["_per_episode"][m].values()), "episodes")
        out[m], out[f"{m}_ci95"] = 100 * interval.mean, 100 * interval.half
    return out


def results_table(
    store: Store,
    runs: list[Run],
    split: str = "test",
    blank: str | None = None,
    blank_mode: str | None = None,
):
    """The paper's Table 1: one row per method, Heard / Unheard x SPL / SR / SNA (in %).

    Each cell is the mean over the group's runs (seeds) with its Student-t 95 % interval; with
    one run the interval is over that run's episodes and the cell says so. Cells also say how
    many runs, episodes and draws they hold and which checkpoint of each run was scored.
    """
    # Kept as the run results are, whole: its cells' bootstrap intervals are most of its time
    # once the results are kept.
    stamps = store.episode_stamps([r.id for r in runs])
    key = (store.url, split, blank, blank_mode,
           tuple((_identity(r), stamps[r.id]) for r in runs))  # fmt: skip
    with _RESULTS_LOCK:
        kept = _TABLES.get(key)
    if kept is None:
        kept = _results_table(store, runs, split, blank, blank_mode, stamps)
        with _RESULTS_LOCK:
            _TABLES[key] = kept
            while len(_TABLES) > MOST_KEPT_TABLES:
                _TABLES.popitem(last=False)
    return copy.deepcopy(kept)


MOST_KEPT_TABLES = 64
_TABLES: OrderedDict = OrderedDict()


def _results_table(store, runs, split, blank, blank_mode, stamps) -> dict:
    rows = []
    results = run_results(store, runs, split, blank, blank_mode, stamps)
    scored = dict(zip([r.id for r in runs], results, strict=True))
    for g in groups(runs, ignore=("sounds",)):
        row: dict = {"label": g.label, "runs": [r.id for r in g.runs], "cells": {}}
        for sounds in ("heard", "unheard"):
            results = [
                r
                for r in (scored[run.id] for run in g.runs if run.sounds == sounds)
                if r is not None
            ]
            if results:
                row["cells"][sounds] = cell(results)
        if row["cells"]:
            rows.append(row)
    checkpoint = "best val checkpoint" if split == "test" else "latest evaluated checkpoint"
    return {
        "split": split,
        "blank": blank,
        "blank_mode": blank_mode,
        "columns": [f"{s} {m}" for s in ("heard", "unheard") for m in ("SPL", "SR", "SNA")],
        "interval": "95 % Student-t over seeds (over episodes for a single seed)",
        "protocol": f"{split} episodes of each run's {checkpoint}, averaged over its draws",
        "rows": rows,
    }


def compare(
    store: Store,
    a: list[Run],
    b: list[Run],
    metric: str = "spl",
    split: str = "test",
    margin: float = 2.0,
    blank: str | None = None,
    blank_mode: str | None = None,
) -> dict:
    """Group ``a`` minus group ``b`` on ``metric`` (points), paired on shared episodes, with
    Welch's test over seeds, TOST within ``margin`` and the probability of improvement.
    Kept as the run results are (the page asks for a claim alone and in its family)."""
    stamps = store.episode_stamps([r.id for r in [*a, *b]])
    key = (store.url, metric, split, margin, blank, blank_mode,
           tuple((_identity(r), stamps[r.id]) for r in a),
           tuple((_identity(r), stamps[r.id]) for r in b))  # fmt: skip
    with _RESULTS_LOCK:
        kept = _COMPARISONS.get(key)
    if kept is None:
        kept = _compare(store, a, b, metric, split, margin, blank, blank_mode, stamps)
        with _RESULTS_LOCK:
            _COMPARISONS[key] = kept
            while len(_COMPARISONS) > MOST_KEPT_TABLES:
                _COMPARISONS.popitem(last=False)
    return copy.deepcopy(kept)


_COMPARISONS: OrderedDict = OrderedDict()


def _compare(store, a, b, metric, split, margin, blank, blank_mode, stamps) -> dict:
    if metric not in COMPARE_METRICS:
        raise ValueError(f"metric: {metric!r} is not one of {', '.join(COMPARE_METRICS)}")
    key = COMPARE_METRICS[metric]
    # Pairing on episode ids only means something on the same episodes and simulator.
    for name, value in (
        ("datasets", lambda run: run.dataset),
        ("sounds", lambda run: run.sounds),
        ("simulator versions", lambda run: sim_version_of(run.config)),
    ):
        values = {str(value(run)) for run in [*a, *b]}
        if len(values) > 1:
            # In words, with the runs of each value (never a Python list's repr).
            sides = "; ".join(
                f"{v} (runs {', '.join(str(r.id) for r in [*a, *b] if str(value(r)) == v)})"
                for v in sorted(values)
            )
            raise ValueError(
                f"a and b mix {name}: {sides}. Compare runs on the same "
                "dataset, sounds and simulator version"
            )
    sides = []
    for name, group in (("a", a), ("b", b)):
        results = run_results(store, group, split, blank, blank_mode, stamps)
        missing = [run.id for run, r in zip(group, results, strict=True) if r is None]
        if missing:
            raise ValueError(
                f"{name}: run(s) {', '.join(map(str, missing))} have no {split} evaluation"
                + (f" with {blank} blanked" if blank else "")
            )
        sides.append(results)
    result = stats.compare(
        [(r["seed"], r["_per_episode"][key]) for r in sides[0]],
        [(r["seed"], r["_per_episode"][key]) for r in sides[1]],
        metric=metric,
        margin=margin,
    )
    improvement = stats.probability_of_improvement(result.a_runs, result.b_runs)
    # What a test over these seeds can find at all: an "inconclusive" is read against it.
    sd, detectable = stats.sensitivity(result.a_runs, result.b_runs)
    # Labelled together, so two groups of one method are told apart by what differs.
    together = groups([*a, *b])
    labels = []
    for side in (a, b):
        ids = {run.id for run in side}
        owner = [g.label for g in together if ids <= {run.id for run in g.runs}]
        labels.append(owner[0] if owner else "mixed runs")
    out = result.to_dict()
    out.update(
        split=split,
        blank=blank,
        a={"label": labels[0], "runs": [r["run"] for r in sides[0]]},
        b={"label": labels[1], "runs": [r["run"] for r in sides[1]]},
        draws=sorted({r["draws"] for side in sides for r in side}),
        checkpoints={str(r["run"]): r["checkpoint"] for side in sides for r in side},
        probability_of_improvement=improvement.to_dict(),
        sensitivity={
            "seed_sd": sd,
            "detectable": detectable,
            "power": stats.POWER,
            "alpha": stats.ALPHA,
        },
        sentence=sentence(labels[0], labels[1], split, result),
    )
    return out


def _minus(text: str) -> str:
    return text.replace("-", "\u2212")  # a typographic minus, as in a paper


def sentence(label_a: str, label_b: str, split: str, result: stats.Comparison) -> str:
    """The comparison in one sentence, e.g. "CRFN − AV-Nav, test SPL: +2.1 [−0.8, 5.0] points
    over 5 seeds; not significant (p = 0.14); not equivalent within ±2"."""
    d = result.difference
    metric = {"spl": "SPL", "sr": "SR", "sna": "SNA", "softspl": "SoftSPL"}[result.metric]
    if d.over != "seeds":
        over = (
            f"over {result.episodes} episodes ({result.n_a} vs {result.n_b} runs: no interval "
            "over seeds)"
        )
    elif result.n_a == result.n_b:
        over = f"over {result.n_a} seeds"
    else:
        over = f"over {result.n_a} vs {result.n_b} seeds"
    numbers = _minus(f"{d.mean:+.1f} [{d.low:.1f}, {d.high:.1f}]")
    # The p of one claim: several compared together need Holm (avnav study does it).
    text = f"{label_a} \u2212 {label_b}, {split} {metric}: {numbers} points {over}; " + (
        result.describe(".2g", ", unadjusted: one claim")
    )
    return text + (f"; {without_assumptions(result)}" if result.permutation else "")


def without_assumptions(result: stats.Comparison) -> str:
    """The tests over seeds that assume no distribution, in words: "permutation p = 0.1 (all 20
    relabellings), Mann-Whitney p = 0.1"."""
    perm = result.permutation
    how = (f"all {perm.relabellings:,} relabellings" if perm.exact
           else f"{perm.relabellings:,} random relabellings, \u00b1{perm.error:.2g}")  # fmt: skip
    return f"permutation p = {perm.p:.2g} ({how}), Mann-Whitney p = {result.p_mann_whitney:.2g}"
