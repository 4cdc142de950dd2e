"""Evaluation (and sampled training) episodes, and one episode across runs side by side."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Depends, Query

from ... import queries
from ...store import Store
from ..deps import RunId, get_store
from ..schemas import EpisodeOut, EpisodePage
from .runs import get_run, runs_by_ids

router = APIRouter(tags=["episodes"])


@router.get("/api/runs/{run_id}/episodes", response_model=EpisodePage)
def run_episodes(
    run_id: RunId,
    store: Store = Depends(get_store),
    kind: Literal["eval", "train"] | None = None,
    split: Literal["train", "val", "test"] | None = None,
    sounds: Literal["heard", "unheard"] | None = None,
    checkpoint: int | None = Query(None, ge=0, le=2**62, description="checkpoint update"),
    blank: Literal["none", "audio", "visual"] | None = Query(
        None, description="modality probe: 'none' = normal episodes only"
    ),
    episode_id: str | None = Query(None, max_length=64),
    limit: int = Query(100, ge=1, le=1000),
    offset: int = Query(0, ge=0, le=2**62),
):
    get_run(store, run_id)
    where = queries.EpisodeFilter(kind, split, sounds, checkpoint, blank, episode_id)
    total, page = queries.episodes(store, run_id, where, limit, offset)
    return EpisodePage(total=total, limit=limit, offset=offset, items=page)


@router.get("/api/episodes/compare", response_model=dict[str, EpisodeOut | None])
def compare(
    store: Store = Depends(get_store),
    runs: str = Query(..., max_length=500, description="comma-separated run ids"),
    episode_id: str = Query(..., max_length=64),
    split: Literal["val", "test"] = "val",
    sounds: Literal["heard", "unheard"] = "heard",
):
    """The same episode as each run last evaluated it (null where a run has not)."""
    ids = [r.id for r in runs_by_ids(store, runs, most=16)]
    found = queries.same_episode(store, ids, episode_id, split, sounds)
    return {str(k): v for k, v in found.items()}
