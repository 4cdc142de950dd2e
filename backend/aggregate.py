"""Seed aggregation: curves grouped by config minus seed, and the paper's results table.

A *group* is every run whose config is the same once the seed (and the knobs that change speed,
not results) are left out. Curves are resampled on a common step grid and averaged over the runs
that reached each step, so runs of unequal length are fine: the band narrows to the runs still
present and ``n`` says how many there are at each step.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from trainer.evaluate import mean_interval

from .models import Run
from .store import Store

# Fields that do not change what is learned (or that aggregation is over).
NOT_IN_GROUP = ("seed", "torch_threads", "device", "cpus", "gpus", "checkpoint_interval",
                "keep_checkpoints", "train_episode_log_interval", "eval_interval")  # fmt: skip
BANDS = {
    "std": "mean ± 1 standard deviation over seeds",
    "ci95": "mean ± 95 % confidence interval over seeds (Student t)",
}
METRICS = ("spl", "success", "sna")


@dataclass
class Group:
    key: str  # canonical JSON of the config without NOT_IN_GROUP
    label: str
    runs: list[Run] = field(default_factory=list)


def group_config(config: dict, ignore: tuple[str, ...] = ()) -> dict:
    return {k: v for k, v in config.items() if k not in NOT_IN_GROUP + ignore}


def method_label(config: dict) -> str:
    """How the paper names a method: the fusion, CRFN's beta_init, single-modality agents."""
    fusion = config.get("fusion", "concat")
    if not config.get("audio", True):
        name = f"{config.get('visual', 'depth')} only"
    elif config.get("visual") == "none":
        name = "audio only"
    else:
        name = {
            "concat": "AV-Nav (concat)",
            "crfn": f"CRFN (β={config.get('beta_init')})",
            "crfn-nofc": "CRFN w/o fusion controller",
            "attention": "Self-attention fusion",
        }.get(fusion, fusion)
    return name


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
    labels = [g.label for g in out]
    for g in out:
        if labels.count(g.label) > 1:
            mine = json.loads(g.key)
            others = [json.loads(o.key) for o in out if o is not g and o.label == g.label]
            diff = sorted(k for k in mine if any(o.get(k) != mine[k] for o in others))
            g.label += " (" + ", ".join(f"{k}={mine[k]}" for k in diff[:3]) + ")"
    return out


def band_halfwidth(values: np.ndarray, n: np.ndarray, band: str) -> np.ndarray:
    """Half-width per step of the band over the runs (columns of NaN are runs not there)."""
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # steps where one run is left: no sd
        sd = np.nanstd(values, axis=0, ddof=1) if values.shape[0] > 1 else np.zeros(values.shape[1])
        sd = np.where(n > 1, sd, 0.0)
        if band == "std":
            return sd
        t = stats.t.ppf(0.975, np.maximum(n - 1, 1))
        return np.where(n > 1, t * sd / np.sqrt(np.maximum(n, 1)), 0.0)


def curves(
    store: Store, runs: list[Run], key: str, axis: str = "update", band: str = "std",
    points: int = 200,
) -> dict:  # fmt: skip
    """Per group: the mean of ``key`` over its runs on a common step grid, with the band."""
    if band not in BANDS:
        raise ValueError(f"band: {band!r} is not one of {', '.join(BANDS)}")
    out = []
    for g in groups(runs):
        series = []
        for run in g.runs:
            rows = store.series(run.id, key)
            if rows:
                x = np.array([r[0] if axis == "update" else r[1] for r in rows], dtype=np.float64)
                series.append((run.id, x, np.array([r[2] for r in rows], dtype=np.float64)))
        if not series:
            continue
        lo = min(s[1][0] for s in series)
        hi = max(s[1][-1] for s in series)
        grid = np.unique(np.linspace(lo, hi, points).round())
        values = np.full((len(series), len(grid)), np.nan)
        for i, (_, x, y) in enumerate(series):
            inside = (grid >= x[0]) & (grid <= x[-1])  # no extrapolation past a run's end
            values[i, inside] = np.interp(grid[inside], x, y)
        n = np.sum(~np.isnan(values), axis=0)
        with np.errstate(invalid="ignore"):
            mean = np.nanmean(values, axis=0)
        half = band_halfwidth(values, n, band)
        out.append(
            {
                "label": g.label,
                "runs": [s[0] for s in series],
                "x": grid.tolist(),
                "mean": mean.tolist(),
                "lower": (mean - half).tolist(),
                "upper": (mean + half).tolist(),
                "n": n.tolist(),
            }
        )
    return {"key": key, "axis": axis, "band": band, "band_meaning": BANDS[band], "groups": out}


def run_result(store: Store, run: Run, split: str, blank: str | None = None) -> dict | None:
    """A run's mean SPL / SR / SNA on ``split`` at its latest evaluated checkpoint."""
    episodes = [
        e for e in store.episodes(run.id, kind="eval") if e.split == split and e.blank == blank
    ]
    if not episodes:
        return None
    last = max(e.checkpoint_update or 0 for e in episodes)
    chosen = [e for e in episodes if (e.checkpoint_update or 0) == last]
    return {
        "checkpoint": last,
        "episodes": len(chosen),
        **{m: float(np.mean([getattr(e, m) for e in chosen])) for m in METRICS},
        "_per_episode": {m: [getattr(e, m) for e in chosen] for m in METRICS},
    }


def results_table(store: Store, runs: list[Run], split: str = "val", blank: str | None = None):
    """The paper's Table 1: one row per method, Heard / Unheard x SPL / SR / SNA (in %).

    Each cell is the mean over the group's runs (seeds) with its 95 % interval; with one run
    the interval is over that run's episodes. ``n`` is the number of runs in the cell.
    """
    rows = []
    for g in groups(runs, ignore=("sounds",)):
        row: dict = {"label": g.label, "runs": [r.id for r in g.runs], "cells": {}}
        for sounds in ("heard", "unheard"):
            results = [
                r
                for r in (
                    run_result(store, run, split, blank) for run in g.runs if run.sounds == sounds
                )
                if r is not None
            ]
            if not results:
                continue
            cell = {"n": len(results), "episodes": sum(r["episodes"] for r in results)}
            for m in METRICS:
                if len(results) > 1:
                    mean, half = mean_interval([r[m] for r in results])
                else:
                    mean, half = mean_interval(results[0]["_per_episode"][m])
                cell[m], cell[f"{m}_ci95"] = 100 * mean, 100 * half
            row["cells"][sounds] = cell
        if row["cells"]:
            rows.append(row)
    return {
        "split": split,
        "blank": blank,
        "columns": [f"{s} {m}" for s in ("heard", "unheard") for m in ("SPL", "SR", "SNA")],
        "interval": "95 % interval over seeds (over episodes for a single run)",
        "rows": rows,
    }
