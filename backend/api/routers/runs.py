"""Runs: list (filters, search, sort, pages), create, detail, cancel, tags and notes, files."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Literal

from fastapi import APIRouter, Depends, HTTPException, Query, Request
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse, JSONResponse

from trainer.config import RunConfig

from ... import aggregate, queries
from ...models import Run
from ...settings import Settings
from ...store import RunStateError, Store, remove_run_folder
from ...sweeps import base_config, expand
from ...worker import LOG_FILE
from ..deps import (
    MAX_ID,
    RunId,
    check_client_configs,
    get_settings,
    get_store,
    id_list,
    not_found,
    require_token,
)
from ..run_fields import given
from ..schemas import (
    CheckpointOut,
    CreatedRuns,
    CreateRuns,
    Evaluation,
    ResumeRun,
    RunBatch,
    RunDetail,
    RunLog,
    RunPage,
    RunPatch,
    Source,
    Status,
    run_summary,
)

router = APIRouter(prefix="/api/runs", tags=["runs"])
Sort = Literal[tuple(f"{order}{column}" for column in queries.SORTABLE for order in ("-", ""))]
_FIELD = "|".join(RunConfig.model_fields)
FIELD_LIST = f"^(({_FIELD})(,({_FIELD}))*)?$"  # RunConfig field names, comma-separated


def get_run(store: Store, run_id: int) -> Run:
    run = store.get_run(run_id)
    if run is None:
        raise not_found("run", run_id)
    return run


def run_ids(most: int = 200, description: str = "comma-separated run ids"):
    """A query parameter of 1 to ``most`` run ids, e.g. ``3,7,9``: its pattern (in the OpenAPI
    document) is what FastAPI checks, so a request that breaks it is a 422 before the route."""
    return Query(..., max_length=2000, pattern=id_list(most), description=description)


def parse_run_ids(text: str) -> list[int]:
    """``"3,7,9,3"`` (checked by ``run_ids``) -> [3, 7, 9]."""
    return list(dict.fromkeys(int(r) for r in text.split(",")))


def runs_by_ids(store: Store, text: str) -> list[Run]:
    """``"3,7,9"`` -> those runs (404 naming the first missing one)."""
    return [get_run(store, i) for i in parse_run_ids(text)]


@router.get("", response_model=RunPage)
def list_runs(
    store: Store = Depends(get_store),
    status: Status | None = None,
    preset: str | None = Query(None, max_length=100),
    fusion: str | None = Query(None, max_length=32),
    tag: str | None = Query(None, max_length=100),
    sweep_id: int | None = Query(None, ge=0, le=MAX_ID),
    q: str | None = Query(None, max_length=200, description="search name, preset, dataset, notes"),
    sort: Sort = Query("-id", description="a column; '-' first: descending"),
    limit: int = Query(50, ge=1, le=1000),
    offset: int = Query(0, ge=0, le=MAX_ID),
    archived: bool = Query(False, description="true: only archived runs (hidden otherwise)"),
    source: Source | None = Query(None, description="where the runs come from"),
    fields: str = Query(
        "",
        max_length=500,
        description="comma-separated RunConfig fields to send per run",
        # Checked below (naming the unknown ones), exactly as the document's pattern says.
        json_schema_extra={"pattern": FIELD_LIST},
    ),
):
    where = queries.RunFilter(status, preset, fusion, tag, sweep_id, q, archived, source)
    chosen = fields.split(",") if fields else []
    unknown = [f for f in chosen if f not in RunConfig.model_fields]
    if unknown:
        raise HTTPException(422, f"fields: not RunConfig fields: {', '.join(map(repr, unknown))}")
    total, page = queries.list_runs(store, where, sort, limit, offset, bool(chosen))
    items = [run_summary(r) for r in page]
    defaults = {f: RunConfig.model_fields[f].default for f in chosen}
    for item, row in zip(items, page, strict=True):
        # null when none are asked for; a config stored before a field existed has its default
        item["fields"] = {f: row.config.get(f, defaults[f]) for f in chosen} if chosen else None
    return JSONResponse({"total": total, "limit": limit, "offset": offset, "items": items})


@router.post("", status_code=201, response_model=CreatedRuns, dependencies=[Depends(require_token)])
def create_runs(
    body: CreateRuns,
    store: Store = Depends(get_store),
    settings: Settings = Depends(get_settings),
):
    """Queue one run (or one per seed) from a preset and/or ``RunConfig`` fields."""
    configs = expand(base_config(body.preset, given(body.config)), {}, body.seeds)
    check_client_configs(configs, settings)
    sweep = None
    if body.seeds > 1:
        sweep = {"base_config": configs[0].model_dump(), "grid": {}, "seeds": body.seeds}
    ids = store.create_runs(configs, body.preset, body.name, body.tags, sweep)
    return CreatedRuns(ids=ids, count=len(ids), sweep_id=store.get_run(ids[0]).sweep_id)


@router.get("/batch", response_model=RunBatch)
def run_batch(
    ids: str = run_ids(description="comma-separated run ids (at most 200)"),
    results: bool = Query(
        True,
        description="false: without each run's test result (``result`` null), the costliest "
        "part; the Compare page takes Table 1 for the results instead",
    ),
    store: Store = Depends(get_store),
):
    """Several runs with their results, which of the ids have no run, and the metric keys they
    logged: what the Compare page needs, in one request."""
    found = {i: store.get_run(i) for i in parse_run_ids(ids)}
    present = [r for r in found.values() if r]
    return RunBatch(
        runs=[
            RunDetail.of(r, aggregate.run_summary(store, r) if results else None) for r in present
        ],  # fmt: skip
        missing=[i for i, r in found.items() if r is None],
        keys=queries.metric_keys_of(store, [r.id for r in present]) if present else [],
        labels=aggregate.run_labels(present),
    )


# ``{run_id:int}``: only digits route here, so PATCH /api/runs/batch is a 405 (GET is batch's
# only method), not a run id that fails to parse.
@router.get("/{run_id:int}", response_model=RunDetail)
def run_detail(run_id: RunId, store: Store = Depends(get_store)):
    """The run, with its result (test episodes of its best val checkpoint) once it has one."""
    run = get_run(store, run_id)
    return RunDetail.of(run, aggregate.run_summary(store, run))


@router.patch("/{run_id:int}", response_model=RunDetail, dependencies=[Depends(require_token)])
def patch_run(run_id: RunId, body: RunPatch, store: Store = Depends(get_store)):
    """Change a run's tags or notes (nothing else of a run is editable)."""
    if not store.set_meta(run_id, tags=body.tags, notes=body.notes):
        raise not_found("run", run_id)
    return RunDetail.of(get_run(store, run_id))


@router.post("/{run_id}/resume", response_model=RunDetail, dependencies=[Depends(require_token)])
def resume_run(run_id: RunId, body: ResumeRun | None = None, store: Store = Depends(get_store)):
    """Queue a failed or cancelled run again; a worker resumes it from its latest checkpoint
    (409 for a run in another state), with the body's ``config`` changes, e.g. a smaller
    ``lr`` for a run that diverged (only the fields a resume may change: 422 for others)."""
    overrides = given(body.config) if body is not None else {}
    with _run_errors(run_id):
        return RunDetail.of(store.resume(run_id, overrides))


@router.post("/{run_id}/archive", response_model=RunDetail, dependencies=[Depends(require_token)])
def archive_run(
    run_id: RunId,
    store: Store = Depends(get_store),
    undo: bool = Query(False, description="true: show the run in lists again"),
):
    """Hide a run from lists (``?archived=true`` lists them); nothing it logged is touched."""
    with _run_errors(run_id):
        return RunDetail.of(store.set_archived(run_id, not undo))


@router.delete("/{run_id:int}", dependencies=[Depends(require_token)])
def delete_run(
    run_id: RunId,
    store: Store = Depends(get_store),
    settings: Settings = Depends(get_settings),
    confirm: int = Query(..., ge=0, le=MAX_ID, description="the run id again: deleting is final"),
):
    """Delete a run that is not queued or running: its points, episodes, checkpoints and its
    run folder (when it lies in the runs folder). ``confirm`` must repeat the id."""
    if confirm != run_id:
        raise HTTPException(409, f"confirm={confirm}: repeat the run id ({run_id}) to delete it")
    with _run_errors(run_id):
        folder = store.delete(run_id)
    removed = remove_run_folder(folder, settings.runs_dir)
    return {"deleted": run_id, "run_folder_removed": None if removed is None else str(removed)}


@contextlib.contextmanager
def _run_errors(run_id: int):
    try:
        yield
    except KeyError:
        raise not_found("run", run_id) from None
    except RunStateError as exc:
        raise HTTPException(409, str(exc)) from None


@router.post("/{run_id}/cancel", response_model=RunDetail, dependencies=[Depends(require_token)])
def cancel_run(run_id: RunId, store: Store = Depends(get_store)):
    """Cancel a queued run now; a running one stops at its next update (its worker saves it)."""
    with _run_errors(run_id):
        store.request_cancel(run_id)
    return RunDetail.of(get_run(store, run_id))


@router.get("/{run_id}/checkpoints", response_model=list[CheckpointOut])
def run_checkpoints(run_id: RunId, store: Store = Depends(get_store)):
    get_run(store, run_id)
    return queries.checkpoints(store, run_id)


@router.get("/{run_id}/evaluations", response_model=list[Evaluation])
def run_evaluations(
    run_id: RunId,
    split: Literal["val", "test"] = "val",
    store: Store = Depends(get_store),
):
    """Every checkpoint the run evaluated on ``split``: SPL / SR / SNA in % with their 95 %
    intervals over episodes (the val checks of training, or the test evaluation)."""
    return aggregate.evaluations(store, get_run(store, run_id), split)


def within_runs(settings: Settings, path: str, what: str) -> Path:
    """A stored path, resolved, only if it lies inside the runs folder (403 otherwise: nothing
    else is served, whatever the database says)."""
    resolved = Path(path).resolve()
    if not resolved.is_relative_to(settings.runs_dir.resolve()):
        raise HTTPException(403, f"the {what} is outside the runs folder; it is not served")
    return resolved


def inside_runs(settings: Settings, path: str | None, what: str) -> Path:
    """A stored file inside the runs folder (404 if the run has none or it is missing)."""
    if not path:
        raise HTTPException(404, f"this run has no {what} yet")
    resolved = within_runs(settings, path, what)
    if not resolved.is_file():
        raise HTTPException(404, f"the {what} file is missing")
    return resolved


LOG_TAIL_BYTES = 64 * 1024


@router.get("/{run_id}/log", response_model=RunLog)
def run_log(
    run_id: RunId,
    offset: int = Query(
        -1, ge=-1, le=2**62, description="byte to read from (a previous answer's end); -1: the tail"
    ),
    store: Store = Depends(get_store),
    settings: Settings = Depends(get_settings),
):
    """What the run's training processes wrote (its log: phases, a summary every 30 s, each
    evaluation, checkpoints, warnings and tracebacks), from ``offset`` or its last 64 KiB."""
    run = get_run(store, run_id)
    if not run.run_dir:  # an imported run, or one no worker has started
        return RunLog(text="", start=0, end=0, exists=False)
    path = within_runs(settings, str(Path(run.run_dir) / LOG_FILE), "run's log")
    if not path.is_file():
        return RunLog(text="", start=0, end=0, exists=False)
    with open(path, "rb") as f:
        size = f.seek(0, 2)
        start = max(0, size - LOG_TAIL_BYTES) if offset < 0 else min(offset, size)
        f.seek(start)
        data = f.read(LOG_TAIL_BYTES)
    # A read may begin or end inside a UTF-8 character: replaced, never an error.
    return RunLog(
        text=data.decode("utf-8", "replace"), start=start, end=start + len(data), exists=True
    )


@router.get(
    "/{run_id}/recording.rrd",
    response_class=FileResponse,
    responses={200: {"content": {"application/octet-stream": {}}}},
)
async def recording(
    run_id: RunId, store: Store = Depends(get_store), settings: Settings = Depends(get_settings)
):
    """The run's Rerun recording (open it with ``rerun FILE`` or GET .../rerun)."""
    run = await run_in_threadpool(get_run, store, run_id)
    path = inside_runs(settings, run.recording_path, "recording")
    return FileResponse(path, media_type="application/octet-stream", filename=f"run{run_id}.rrd")


@router.post("/{run_id}/rerun", dependencies=[Depends(require_token)])
async def open_in_rerun(
    run_id: RunId,
    request: Request,
    store: Store = Depends(get_store),
    settings: Settings = Depends(get_settings),
):
    """Serve the recording in the Rerun web viewer of the installed SDK (on 127.0.0.1)."""
    run = await run_in_threadpool(get_run, store, run_id)
    path = inside_runs(settings, run.recording_path, "recording")
    try:
        url = await run_in_threadpool(request.app.state.rerun.open, path)
    except RuntimeError as exc:
        raise HTTPException(503, str(exc)) from None
    return {"url": url}
