"""The FastAPI application: routers, error handling, and the built dashboard at ``/``.

``create_app(settings)`` opens (and migrates) the store once; tests build their own app on a
temporary database, ``avnav serve`` and ``avnav up`` run it with uvicorn.
"""

from __future__ import annotations

import contextlib
import threading
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles

from trainer.config import ConfigError

from .. import ingest
from ..db import StoreError
from ..rerun_web import RerunViewers
from ..settings import Settings, load_settings
from ..store import Store
from .feeds import Feeds
from .guard import RequestGuard, allowed_hosts
from .methods import AllowedMethods
from .routers import (
    client,
    episodes,
    events,
    meta,
    metrics,
    notifications,
    queue,
    results,
    runs,
    shipped,
    sweep_view,
    sweeps,
    viewer,
)
from .schemas import ErrorOut

FRONTEND_DIST = Path(__file__).resolve().parents[2] / "frontend" / "dist"


def _problem(status: int, detail: str, problems: list[dict] | None = None) -> JSONResponse:
    body: dict = {"detail": detail}
    if problems:
        body["problems"] = problems
    return JSONResponse(body, status_code=status)


def _field(loc: tuple) -> str:
    """('body', 'config', 'beta_init') -> 'config.beta_init'; queries keep their name."""
    parts = [str(p) for p in loc if p not in ("body", "query", "path", "header")]
    return ".".join(parts) or "body"


def _fail_quiet_scripts(app: FastAPI) -> None:
    """Mark failed the client runs whose script went quiet (it died without finish()), as a
    worker re-queues its own dead runs. The first look waits a whole timeout after the server
    starts: a script that could not reach a server that was down is not dead."""
    settings, store = app.state.settings, app.state.store
    wait = settings.heartbeat_timeout
    while not app.state.closing.wait(wait):
        wait = min(5.0, settings.heartbeat_timeout / 4)
        try:
            with store.write() as s:
                ingest.fail_stale(s, settings.heartbeat_timeout)
        except StoreError:
            pass  # the database is down: /api/health says so; try again later


def create_app(
    settings: Settings | None = None, store: Store | None = None, bind_host: str = "127.0.0.1"
) -> FastAPI:
    """``bind_host``: where the API listens (the dashboard's links to the viewer use it). The 3D
    viewer has no login, so it listens on ``AVNAV_VIEWER_HOST`` (loopback by default) whatever
    the API's address."""
    settings = settings or load_settings()

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        app.state.viewer = None
        app.state.rerun = RerunViewers()
        if settings.viewer_port is not None:
            from ..viewer import Viewer

            app.state.viewer = Viewer(
                app.state.store,
                host=settings.viewer_host,
                port=settings.viewer_port,
                hosts=allowed_hosts(settings.viewer_host, settings.allowed_hosts),
            )
        stale = threading.Thread(target=_fail_quiet_scripts, args=(app,), daemon=True)
        stale.start()
        try:
            yield
        finally:
            app.state.closing.set()
            app.state.rerun.close_all()
            app.state.feeds.stop_all()
            if app.state.viewer is not None:
                app.state.viewer.stop()

    errors = {
        400: "a Host this server does not answer",
        401: "the token is missing or wrong (AVNAV_TOKEN)",
        403: "a cross-site change, or a file outside the runs folder",
        404: "no such run (or episode, step, file, viewer or API path)",
        409: "well-formed, but it conflicts: with the run's state, or its values with each "
        "other, the stored data or the server's settings (rules no schema can state)",
        415: "a change without a JSON body or the X-AVNav-Client header",
        422: "the request breaks this document's rules: 'problems' names each field",
        503: "the database cannot be reached",
    }
    app = FastAPI(
        lifespan=lifespan,
        # Every error body is {detail, problems?} (ErrorOut), including 422s, whose FastAPI
        # default would be documented as a list.
        responses={code: {"model": ErrorOut, "description": text} for code, text in errors.items()},
        title="AVNav Lab",
        description="Launch, follow and compare audio-visual navigation runs (CRFN vs "
        "the SoundSpaces baseline); export figures and tables.",
        version="0.1.0",
    )
    app.state.settings = settings
    app.state.store = store or Store(settings.database_url)
    app.state.closing = threading.Event()  # set when the server stops: live streams end
    app.state.feeds = Feeds(app.state.store)  # one database poller per live source
    # Added first, so inside the guard: a request from a foreign Host is refused before either.
    app.add_middleware(AllowedMethods, router=app.router)
    app.add_middleware(RequestGuard, hosts=allowed_hosts(bind_host, settings.allowed_hosts))

    # Every rule of a single field is in the document (FastAPI's 422s); what reaches RunConfig
    # and fails is how fields go together, or a path outside AVNAV_DATA: a conflict.
    @app.exception_handler(ConfigError)
    async def config_error(_: Request, exc: ConfigError):
        problems = [{"field": f, "message": m} for f, m in exc.problems]
        return _problem(409, str(exc), problems)

    @app.exception_handler(RequestValidationError)
    async def validation_error(_: Request, exc: RequestValidationError):
        problems = [{"field": _field(tuple(e["loc"])), "message": e["msg"]} for e in exc.errors()]
        detail = "; ".join(f"{p['field']}: {p['message']}" for p in problems)
        return _problem(422, detail, problems)

    @app.exception_handler(StoreError)
    async def store_error(_: Request, exc: StoreError):
        return _problem(503, str(exc))

    # sweep_view before results: its figure path is more specific than results' {name}.{fmt}.
    for module in (meta, runs, client, queue, sweeps, sweep_view, metrics, episodes, events,
                   results, shipped, viewer, notifications):  # fmt: skip
        app.include_router(module.router)

    if (FRONTEND_DIST / "index.html").is_file():
        app.mount("/", StaticFiles(directory=FRONTEND_DIST, html=True), name="dashboard")
    else:

        @app.get("/", include_in_schema=False)
        def no_dashboard():
            return JSONResponse(
                {
                    "detail": "the dashboard is not built (run `make run` or `npm run build` "
                    "in frontend/); the API is under /api, its docs at /docs"
                }
            )

    return app
