"""Health, the RunConfig JSON schema, the presets and fusions (they drive the launch form) and
the metric catalog (the dashboard's panels)."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from sqlalchemy import func, select

from trainer.config import RunConfig
from trainer.fusions import FUSIONS
from trainer.presets import PRESETS
from trainer.tracking import COMPARE_KEYS, METRICS, RUN_PANELS

from ...models import Run, utcnow
from ...settings import Settings
from ...store import Store
from ..deps import get_settings, get_store
from ..schemas import FusionOut, HealthOut, MetricCatalog, PresetOut, iso_utc

router = APIRouter(prefix="/api", tags=["meta"])


@router.get("/health", response_model=HealthOut)
def health(
    request: Request,
    store: Store = Depends(get_store),
    settings: Settings = Depends(get_settings),
):
    """Database reachable, and "degraded" with the reason while it cannot be written (runs
    would fail); run counts by status; the workers with a recent heartbeat; under ``avnav
    up``, the state of the worker it runs and restarts (``local_worker``); the running runs
    that are stalled (``stalled``: no new update or phase for longer than their limit)."""
    with store.read() as s:
        counts = dict(s.execute(select(Run.status, func.count()).group_by(Run.status)).all())
    workers = store.active_workers(settings.heartbeat_timeout)
    problem = store.write_problem()
    return {
        "status": "ok" if problem is None else "degraded",
        "reason": problem,
        "database": store.engine.url.render_as_string(hide_password=True),
        "runs": counts,
        "token_required": settings.token is not None,
        "workers": [
            {
                "id": w.id,
                "host": w.host,
                "max_parallel": w.max_parallel,
                "executor": w.executor,
                "heartbeat_at": iso_utc(w.heartbeat_at),
            }  # fmt: skip
            for w in workers
        ],
        "local_worker": _local_worker(request),
        "stalled": [
            {
                "id": r.id,
                "name": r.name,
                "update": r.update,
                "phase": r.phase,
                "worker_id": r.worker_id,
                "stalled_at": iso_utc(r.stalled_at),
                "quiet_seconds": max(0.0, (utcnow() - r.stalled_at).total_seconds()),
            }
            for r in store.stalled_runs()
        ],
    }


def _local_worker(request: Request) -> dict | None:
    supervisor = getattr(request.app.state, "local_worker", None)
    return None if supervisor is None else supervisor.state()


@router.get("/config/schema")
def config_schema():
    """The JSON schema of ``RunConfig`` (unknown fields are rejected)."""
    return RunConfig.model_json_schema()


@router.get("/presets", response_model=list[PresetOut])
def presets():
    """Every preset: name, group (the paper's experiments first), label and its config."""
    return [
        {"name": name, "group": p["group"], "label": p["label"], "config": p["config"]}
        for name, p in PRESETS.items()
    ]


@router.get("/fusions", response_model=list[FusionOut])
def fusions():
    """The fusion table (trainer/fusions.py): name, how results label it, whether it learns
    beta_v / beta_a, the config fields it takes, whether it has the paper's presets."""
    return [
        {
            "name": name,
            "label": spec.label,
            "learns_betas": spec.learns_betas,
            "params": list(spec.params),
            "in_paper": spec.in_paper,
        }
        for name, spec in FUSIONS.items()
    ]


@router.get("/metrics", response_model=MetricCatalog)
def metric_catalog():
    """Every metric key a run logs and what it means, and the dashboard's first layouts."""
    return {
        "metrics": [{"key": k, "description": d} for k, d in METRICS.items()],
        "run_panels": list(RUN_PANELS),
        "compare_keys": list(COMPARE_KEYS),
    }
