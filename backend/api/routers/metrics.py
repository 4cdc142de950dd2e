"""Metric series of a run: which keys, and each one downsampled server-side."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Query

from ... import queries
from ...store import Store
from ..deps import RunId, get_store
from ..schemas import Axis, Metrics, Series
from .runs import get_run

router = APIRouter(prefix="/api/runs", tags=["metrics"])
MAX_KEYS = 32
# Metric keys hold no comma or space ("val/spl"): 1 to MAX_KEYS of them, as the pattern says.
KEY_LIST = rf"^[^, ]+(,[^, ]+){{0,{MAX_KEYS - 1}}}$"


@router.get("/{run_id}/metrics/keys", response_model=list[str])
def metric_keys(run_id: RunId, store: Store = Depends(get_store)):
    get_run(store, run_id)
    return queries.metric_keys(store, run_id)


@router.get("/{run_id}/metrics", response_model=Metrics)
def metrics(
    run_id: RunId,
    store: Store = Depends(get_store),
    keys: str = Query(
        ..., max_length=2000, pattern=KEY_LIST, description=f"1 to {MAX_KEYS} metric keys, a,b"
    ),
    axis: Axis = "update",
    start: float | None = Query(None, ge=-1e18, le=1e18, description="first step (inclusive)"),
    end: float | None = Query(None, ge=-1e18, le=1e18, description="last step (inclusive)"),
    max_points: int = Query(2000, ge=2, le=100_000),
):
    """Series of ``keys`` along ``axis``; over ``max_points`` points a series is bucketed,
    each bucket giving its mean and its min and max (so spikes survive downsampling)."""
    get_run(store, run_id)
    names = keys.split(",")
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
