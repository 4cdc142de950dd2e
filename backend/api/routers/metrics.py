"""Metric series of a run: which keys, and each one downsampled server-side."""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException, Query

from ... import queries
from ...store import Store
from ..deps import RunId, get_store
from ..schemas import Axis, Metrics, Series
from .runs import get_run

router = APIRouter(prefix="/api/runs", tags=["metrics"])
MAX_KEYS = 32


@router.get("/{run_id}/metrics/keys", response_model=list[str])
def metric_keys(run_id: RunId, store: Store = Depends(get_store)):
    get_run(store, run_id)
    return queries.metric_keys(store, run_id)


@router.get("/{run_id}/metrics", response_model=Metrics)
def metrics(
    run_id: RunId,
    store: Store = Depends(get_store),
    keys: str = Query(..., max_length=2000, description="comma-separated metric keys"),
    axis: Axis = "update",
    start: float | None = Query(None, ge=-1e18, le=1e18, description="first step (inclusive)"),
    end: float | None = Query(None, ge=-1e18, le=1e18, description="last step (inclusive)"),
    max_points: int = Query(2000, ge=2, le=100_000),
):
    """Series of ``keys`` along ``axis``; over ``max_points`` points a series is bucketed,
    each bucket giving its mean and its min and max (so spikes survive downsampling)."""
    get_run(store, run_id)
    names = [k.strip() for k in keys.split(",") if k.strip()]
    if not names:
        raise HTTPException(422, "keys: give at least one metric key")
    if len(names) > MAX_KEYS:
        raise HTTPException(422, f"keys: at most {MAX_KEYS} per request")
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
