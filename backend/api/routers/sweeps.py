"""Sweeps: a preset or base config, a grid over config fields, seeds -> N queued runs."""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException

from ...forecast import estimate
from ...settings import Settings
from ...store import Store
from ...sweeps import MAX_RUNS, base_config, count_runs, expand
from ..deps import check_client_configs, get_settings, get_store, require_token
from ..run_fields import given
from ..schemas import SweepEstimate, SweepIn, SweepOut

router = APIRouter(prefix="/api/sweeps", tags=["sweeps"])


@router.post("", response_model=SweepOut, dependencies=[Depends(require_token)])
def create_sweep(
    body: SweepIn,
    store: Store = Depends(get_store),
    settings: Settings = Depends(get_settings),
):
    """Every grid combination times ``seeds``; ``dry_run`` validates and counts only.

    All runs are validated before any is queued, and they are queued in one transaction.
    """
    grid = given(body.grid)
    planned = count_runs(grid, body.seeds)
    if planned > MAX_RUNS:  # grid x seeds: no schema can bound a product (a 409, not a 422)
        raise HTTPException(409, f"the sweep would queue {planned} runs; the maximum is {MAX_RUNS}")
    base = base_config(body.preset, given(body.config))
    configs = expand(base, grid, body.seeds)
    check_client_configs(configs, settings)
    if body.dry_run:
        times = estimate(store, settings.heartbeat_timeout, [c.model_dump() for c in configs])
        return SweepOut(
            ids=[], count=0, planned=planned, dry_run=True, estimate=SweepEstimate(**times)
        )
    sweep = {"base_config": base, "grid": grid, "seeds": body.seeds}
    ids = store.create_runs(configs, body.preset, body.name, body.tags, sweep)
    sweep_id = store.get_run(ids[0]).sweep_id
    return SweepOut(ids=ids, count=len(ids), sweep_id=sweep_id, planned=planned, dry_run=False)
