"""Health, the RunConfig JSON schema and the presets (they drive the launch form)."""

from __future__ import annotations

from fastapi import APIRouter, Depends
from sqlalchemy import func, select

from trainer.config import RunConfig
from trainer.presets import PRESETS

from ...models import Run, utcnow
from ...settings import Settings
from ...store import Store
from ..deps import get_settings, get_store

router = APIRouter(prefix="/api", tags=["meta"])


@router.get("/health")
def health(store: Store = Depends(get_store), settings: Settings = Depends(get_settings)):
    """Database reachable; run counts by status; whether any worker heartbeat is recent."""
    with store.read() as s:
        counts = dict(s.execute(select(Run.status, func.count()).group_by(Run.status)).all())
        last_beat = s.scalar(select(func.max(Run.heartbeat_at)).where(Run.status == "running"))
    fresh = last_beat is not None and (
        (utcnow() - last_beat).total_seconds() < settings.heartbeat_timeout
    )
    return {
        "status": "ok",
        "database": store.engine.url.render_as_string(hide_password=True),
        "runs": counts,
        "token_required": settings.token is not None,
        "workers_active": fresh,
    }


@router.get("/config/schema")
def config_schema():
    """The JSON schema of ``RunConfig`` (unknown fields are rejected)."""
    return RunConfig.model_json_schema()


@router.get("/presets")
def presets():
    """Every preset: name, group (the paper's experiments first), label and its config."""
    return [
        {"name": name, "group": p["group"], "label": p["label"], "config": p["config"]}
        for name, p in PRESETS.items()
    ]
