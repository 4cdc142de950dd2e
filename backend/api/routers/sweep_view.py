"""Reading sweeps: the list, the named sweep presets, one sweep's view and its figure export.

Registered before results.py: its figure path would take "sweep" as a figure name and refuse it.
"""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Depends, HTTPException, Path, Query
from fastapi.responses import Response

from trainer.presets import SWEEP_PRESETS

from ... import export, sweep_view
from ...store import Store
from ..deps import MAX_ID, get_store, not_found
from ..schemas import SweepPresetOut, SweepSummaryOut, SweepViewOut

router = APIRouter(tags=["sweeps"])
SweepMetric = Literal[tuple(sweep_view.METRICS)]
METRIC = Query("test_spl", description="test_spl: the test SPL of each run's best val checkpoint")
SweepId = Annotated[int, Path(ge=0, le=MAX_ID, description="sweep id")]


@router.get("/api/sweeps", response_model=list[SweepSummaryOut])
def list_sweeps(store: Store = Depends(get_store)):
    """Every sweep, newest first: its swept fields, seeds and how many of its runs finished."""
    return sweep_view.list_sweeps(store)


@router.get("/api/sweeps/presets", response_model=list[SweepPresetOut])
def sweep_presets():
    """Named sweeps (the paper's beta_init ablation): a preset, a grid and seeds, which
    ``POST /api/sweeps`` (or ``avnav submit --sweep-preset``) queues."""
    return [{"name": name, **p} for name, p in SWEEP_PRESETS.items()]


def _view(store: Store, sweep_id: int, metric: str) -> dict:
    try:
        return sweep_view.sweep_view(store, sweep_id, metric)
    except sweep_view.UnknownSweep:
        raise not_found("sweep", sweep_id) from None


# ``{sweep_id:int}``: only digits route here (as run ids do), so a dry run's null sweep_id
# followed as a link (/api/sweeps/null) is a 404, not an id that fails to parse.
@router.get("/api/sweeps/{sweep_id:int}", response_model=SweepViewOut)
def get_sweep(sweep_id: SweepId, metric: SweepMetric = METRIC, store: Store = Depends(get_store)):
    """The sweep's runs with their swept values and score on ``metric`` (in %, best first), and
    per swept field and value: the runs' points, their mean with its 95 % Student-t interval
    and n."""
    return _view(store, sweep_id, metric)


@router.get(
    "/api/export/figures/sweep.{fmt}",
    response_class=Response,
    responses={200: {"content": {m: {} for m in (*export.FORMATS.values(), "text/csv")}}},
)
def export_sweep_figure(
    fmt: Literal["pdf", "svg", "png", "csv"],
    sweep: int = Query(..., ge=0, le=MAX_ID, description="sweep id"),
    metric: SweepMetric = METRIC,
    width: Literal["column", "page", "one", "two"] = "page",
    store: Store = Depends(get_store),
):
    """The sweep page's figure (``csv``: its points and means), for the same ``metric``."""
    from ...export_sweep import sweep_figure

    view = _view(store, sweep, metric)
    try:
        figure = sweep_figure(view, width)
    except ValueError as exc:  # nothing to draw yet: the sweep is fine, its runs are not done
        raise HTTPException(409, str(exc)) from None
    media = {**export.FORMATS, "csv": "text/csv"}[fmt]
    headers = {"Content-Disposition": f'attachment; filename="sweep-{sweep}.{fmt}"'}
    return Response(figure.render(fmt), media_type=media, headers=headers)
