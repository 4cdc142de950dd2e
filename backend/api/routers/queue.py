"""The queue's forecast: when each running and queued run will be done."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from ...forecast import forecast
from ...settings import Settings
from ...store import Store
from ..deps import get_settings, get_store
from ..schemas import QueueOut

router = APIRouter(prefix="/api", tags=["runs"])


@router.get("/queue", response_model=QueueOut)
def queue(store: Store = Depends(get_store), settings: Settings = Depends(get_settings)):
    """The running runs (their own ETA) and the queued ones (each the median wall-clock of the
    latest finished runs that did the same work, or else of the running ones' projections),
    laid onto the live workers' slots oldest first."""
    plan = forecast(store, settings.heartbeat_timeout)
    return {
        "slots": plan.slots,
        "runs": [
            {
                "id": r.id,
                "status": r.status,
                "expected_seconds": r.expected.seconds,
                "expected_from": r.expected.runs,
                "expected_projected": r.expected.projected,
                "starts_in_seconds": r.starts_in,
                "done_in_seconds": r.done_in,
            }
            for r in plan.runs
        ],
        "done_in_seconds": plan.done_in,
        "work_seconds": plan.work_seconds,
    }
