"""Metric series of a run: which keys, and each one downsampled server-side."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Query

from ... import queries
from ...store import Store
from ..deps import MAX_KEYS, MetricKey, RunId, get_store, named_keys
from ..schemas import Axis, Metrics, Series
from .runs import get_run

router = APIRouter(prefix="/api/runs", tags=["metrics"])
# `keys`: keys without a comma or a space ("val/spl,loss/value"), as the pattern says; `key`
# (repeated) takes any key. 1 to MAX_KEYS of them in all.
KEY_LIST = rf"^[^, ]+(,[^, ]+){{0,{MAX_KEYS - 1}}}$"
KEYS = Query(None, max_length=2000, pattern=KEY_LIST, description="metric keys: a,b")
KEY = Query([], description="a metric key, once per key: any key (commas, spaces)")


@router.get("/{run_id}/metrics/keys", response_model=list[str])
def metric_keys(run_id: RunId, store: Store = Depends(get_store)):
    get_run(store, run_id)
    return queries.metric_keys(store, run_id)


@router.get("/{run_id}/metrics", response_model=Metrics)
def metrics(
    run_id: RunId,
    store: Store = Depends(get_store),
    keys: str | None = KEYS,
    key: list[MetricKey] = KEY,
    axis: Axis = "update",
    start: float | None = Query(None, ge=-1e18, le=1e18, description="first step (inclusive)"),
    end: float | None = Query(None, ge=-1e18, le=1e18, description="last step (inclusive)"),
    max_points: int = Query(2000, ge=2, le=100_000),
):
    """Series of ``keys`` and each ``key`` (1 to 32 in all, else 409) along ``axis``; over
    ``max_points`` points a series is bucketed, each bucket giving its mean and its min and
    max (so spikes survive downsampling)."""
    get_run(store, run_id)
    names = named_keys(keys, key, MAX_KEYS)
    # Read first: a stream started from here may repeat a point, never skip one.
    cursor = queries.last_point_id(store)
    episodes = queries.last_episode_id(store)
    series = [
        Series(**queries.series(store, run_id, k, axis, start, end, max_points)) for k in names
    ]
    return Metrics(
        run_id=run_id,
        axis=axis,
        series=series,
        last_point_id=cursor,
        cursor=f"{cursor}.{episodes}.",
    )
