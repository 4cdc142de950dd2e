"""A sweep read at a glance: each run's score on one metric, and per swept field and value the
seeds' points with their mean and Student-t 95 % interval (the sweep page and its exports).

The default metric is the protocol's: the test episodes of each run's best val checkpoint
(``aggregate.run_result``). The swept fields are the grid's, less ``seed`` (a grid over seeds
replicates, it ablates nothing). With several fields, a value's points are every run that had
it, whatever the other fields were (the marginal a parallel-coordinates plot brushes on).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from sqlalchemy import func, select

from trainer import stats

from .aggregate import run_result
from .models import Run, Sweep
from .store import Store


@dataclass(frozen=True)
class Metric:
    label: str
    split: str  # "test": the best val checkpoint's test episodes; "val": the last val check
    key: str  # run_result's key, or the logged series' name


# In percent, as the results table and the run page give them.
METRICS = {
    "test_spl": Metric("test SPL (best val checkpoint)", "test", "spl"),
    "test_sr": Metric("test SR (best val checkpoint)", "test", "success"),
    "test_sna": Metric("test SNA (best val checkpoint)", "test", "sna"),
    "val_spl": Metric("last val SPL", "val", "val/spl"),
    "val_sr": Metric("last val SR", "val", "val/sr"),
    "val_sna": Metric("last val SNA", "val", "val/sna"),
}
INTERVAL = "95 % Student-t over seeds (scipy.stats.t); one run: no interval"


class UnknownSweep(LookupError):
    pass


def list_sweeps(store: Store) -> list[dict]:
    """Every sweep, newest first, with how many runs it has and how many finished."""
    counts: dict[int, dict[str, int]] = {}
    with store.read() as s:
        q = select(Run.sweep_id, Run.status, func.count(Run.id)).group_by(Run.sweep_id, Run.status)
        for sweep_id, status, n in s.execute(q.where(Run.sweep_id.is_not(None))):
            counts.setdefault(sweep_id, {})[status] = n
        sweeps = list(s.scalars(select(Sweep).order_by(Sweep.id.desc())))
    return [
        {
            "id": sw.id,
            "name": sw.name,
            "preset": sw.preset,
            "created_at": sw.created_at,
            "fields": swept_fields(sw.grid),
            "seeds": sw.seeds,
            "runs": sum(counts.get(sw.id, {}).values()),
            "finished": counts.get(sw.id, {}).get("finished", 0),
        }
        for sw in sweeps
    ]


def swept_fields(grid: dict) -> list[str]:
    return [k for k in grid if k != "seed"]


def run_metric(store: Store, run: Run, metric: str) -> float | None:
    """A run's score in percent, or None before it has one (queued, running, no test yet)."""
    m = METRICS[metric]
    if m.split == "test":
        result = run_result(store, run, "test")
        value = None if result is None else result[m.key]
    else:
        points = store.series(run.id, m.key)
        value = points[-1][2] if points else None
    return None if value is None or not math.isfinite(value) else 100 * value


def summary(points: list[dict]) -> dict:
    """The mean of the points' values with its Student-t 95 % interval (None with no point)."""
    values = [p["metric"] for p in points]
    if not values:
        return {"n": 0, "mean": None, "low": None, "high": None, "half": None}
    ci = stats.t_interval(values, over="seeds")
    return {"n": ci.n, "mean": ci.mean, "low": ci.low, "high": ci.high, "half": ci.half}


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _same(a: Any, b: Any) -> bool:
    """A run's value is the grid's: numerically for numbers (a grid's 1 is a float field's
    1.0), as JSON otherwise (lists, strings, null)."""
    if _number(a) and _number(b):
        return a == b
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def _as_in_grid(grid_values: list, value: Any) -> Any:
    """The run's value as the grid wrote it (1, not 1.0), so that pages and figures find it on
    the field's axis; a value the grid lacks as it is."""
    return next((g for g in grid_values if _same(g, value)), value)


def ordered_values(values: list) -> list:
    """A grid's values in axis order: numbers ascending, anything else as given."""
    numeric = all(_number(v) for v in values)
    return sorted(values) if numeric else list(values)


def sweep_view(store: Store, sweep_id: int, metric: str = "test_spl") -> dict:
    """The sweep page's numbers (GET /api/sweeps/{id}); UnknownSweep if there is none."""
    if metric not in METRICS:
        raise ValueError(f"metric: {metric!r} is not one of {', '.join(METRICS)}")
    with store.read() as s:
        sweep = s.get(Sweep, sweep_id)
        runs = list(s.scalars(select(Run).where(Run.sweep_id == sweep_id).order_by(Run.id)))
    if sweep is None:
        raise UnknownSweep(f"sweep {sweep_id} does not exist")
    fields = swept_fields(sweep.grid)
    rows = []
    for run in runs:
        rows.append(
            {
                "id": run.id,
                "name": run.name,
                "status": run.status,
                "seed": run.seed,
                "values": {f: _as_in_grid(sweep.grid[f], run.config.get(f)) for f in fields},
                "metric": run_metric(store, run, metric),
            }
        )
    scored = [r for r in rows if r["metric"] is not None]
    per_field = []
    for f in fields:
        values = []
        for v in ordered_values(list(sweep.grid[f])):
            points = [
                {"run": r["id"], "seed": r["seed"], "metric": r["metric"]}
                for r in scored
                if _same(r["values"][f], v)
            ]
            values.append({"value": v, "points": points, **summary(points)})
        per_field.append({"field": f, "values": values})
    # The table's order: best first, runs without a score last (by id).
    rows.sort(key=lambda r: (r["metric"] is None, -(r["metric"] or 0), r["id"]))
    return {
        "id": sweep.id,
        "name": sweep.name,
        "preset": sweep.preset,
        "created_at": sweep.created_at,
        "grid": sweep.grid,
        "seeds": sweep.seeds,
        "fields": fields,
        "metric": metric,
        "metric_label": METRICS[metric].label,
        "unit": "%",
        "interval": INTERVAL,
        "runs": rows,
        "scored": len(scored),
        "per_field": per_field,
        "overall": {
            "points": [{"run": r["id"], "seed": r["seed"], "metric": r["metric"]} for r in scored],
            **summary(scored),
        },
    }
