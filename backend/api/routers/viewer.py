"""The viser 3D viewer: where it listens, and what it shows."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Depends, HTTPException, Request
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, ConfigDict, Field

from ...viewer import VIEW_KEY
from ..deps import MAX_ID, require_token

router = APIRouter(prefix="/api/viewer", tags=["viewer"])


class Show(BaseModel):
    model_config = ConfigDict(extra="forbid")

    view: str = Field(
        pattern=f"^{VIEW_KEY}$",
        description="the view key of the tabs to draw in (GET /api/viewer issues one for each "
        "viewer the dashboard embeds, in its websocket URL ws://<host>:<port>/view/<key>)",
    )
    runs: list[Annotated[int, Field(ge=0, le=MAX_ID)]] = Field(min_length=1, max_length=8)
    episode_id: str = Field(max_length=64)
    split: Literal["val", "test"] = "val"
    sounds: Literal["heard", "unheard"] = "heard"


def _viewer(request: Request):
    viewer = getattr(request.app.state, "viewer", None)
    if viewer is None:
        raise HTTPException(404, "the 3D viewer is off (AVNAV_VIEWER_PORT=off)")
    return viewer


@router.get("")
def viewer_info(request: Request):
    """The viewer's port and a new view key: the dashboard embeds
    http://<this host>:<port>/?websocket=ws://<this host>:<port>/view/<view> in an iframe and
    draws in it with POST /api/viewer/show (the viewer admits no connection without a key it
    issued)."""
    viewer = _viewer(request)
    return {"port": viewer.port, "view": viewer.issue_view()}


@router.post("/show", dependencies=[Depends(require_token)])
async def viewer_show(body: Show, request: Request):
    """Draw one episode as each run last walked it, in the tabs of one view (with a token set,
    changing what a viewer shows needs it, as every change does)."""
    viewer = _viewer(request)
    for run_id in body.runs:
        if request.app.state.store.get_run(run_id) is None:
            raise HTTPException(404, f"run {run_id} does not exist")
    try:
        return await run_in_threadpool(
            viewer.show, body.view, body.runs, body.episode_id, body.split, body.sounds
        )
    except KeyError:
        raise HTTPException(
            404, "no such view (the viewer was restarted): reload the page for a new one"
        ) from None
