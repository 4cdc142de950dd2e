"""Configuration from environment variables (the only place the backend reads them).

| variable | default | meaning |
| --- | --- | --- |
| AVNAV_DATABASE_URL | sqlite:///./experiments.db | SQLAlchemy URL (postgresql+psycopg://...) |
| AVNAV_RUNS | ./runs | run folders (checkpoints, recordings) |
| AVNAV_TOKEN | (unset) | if set, required by every mutating API call |
| AVNAV_HEARTBEAT_TIMEOUT | 60 | seconds without a heartbeat before a running run is re-queued |
| AVNAV_HEARTBEAT_INTERVAL | 5 | seconds between a run's heartbeats |
| AVNAV_DATA | ./data | the only folder API clients may name SoundSpaces data in |
| AVNAV_VIEWER_PORT | 8080 | the viser 3D viewer's port (0: any free port, off: none) |
| AVNAV_VIEWER_HOST | 127.0.0.1 | where the viewer listens (it has no login: 0.0.0.0 exposes it) |
| AVNAV_ALLOWED_HOSTS | (unset) | extra host names the API and the viewer answer (api/guard.py) |
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

DEFAULT_DATABASE_URL = "sqlite:///./experiments.db"


@dataclass(frozen=True)
class Settings:
    database_url: str
    runs_dir: Path
    token: str | None
    heartbeat_timeout: float
    heartbeat_interval: float
    viewer_port: int | None = 8080
    data_dir: Path = Path("data")
    viewer_host: str = "127.0.0.1"
    allowed_hosts: tuple[str, ...] = ()
    # Result bundles shipped with the repository (results/<study>/), offered by the dashboard.
    results_dir: Path = Path(__file__).resolve().parents[1] / "results"


def _float(name: str, default: float) -> float:
    raw = os.environ.get(name)
    if raw is None or raw == "":
        return default
    try:
        value = float(raw)
    except ValueError:
        raise ValueError(f"{name}={raw!r} is not a number") from None
    if value <= 0:
        raise ValueError(f"{name}={raw!r} must be positive")
    return value


def load_settings() -> Settings:
    return Settings(
        database_url=os.environ.get("AVNAV_DATABASE_URL") or DEFAULT_DATABASE_URL,
        runs_dir=Path(os.environ.get("AVNAV_RUNS") or "runs"),
        token=os.environ.get("AVNAV_TOKEN") or None,
        heartbeat_timeout=_float("AVNAV_HEARTBEAT_TIMEOUT", 60.0),
        heartbeat_interval=_float("AVNAV_HEARTBEAT_INTERVAL", 5.0),
        viewer_port=_port("AVNAV_VIEWER_PORT", 8080),
        data_dir=Path(os.environ.get("AVNAV_DATA") or "data"),
        viewer_host=os.environ.get("AVNAV_VIEWER_HOST") or "127.0.0.1",
        results_dir=Path(os.environ["AVNAV_RESULTS"])
        if os.environ.get("AVNAV_RESULTS")
        else Settings.results_dir,
        allowed_hosts=tuple(
            h.strip() for h in os.environ.get("AVNAV_ALLOWED_HOSTS", "").split(",") if h.strip()
        ),
    )


def _port(name: str, default: int) -> int | None:
    raw = (os.environ.get(name) or "").strip().lower()
    if raw == "":
        return default
    if raw == "off":
        return None
    if not raw.isdigit() or int(raw) > 65535:
        raise ValueError(f"{name}={raw!r} is not a port number (0-65535) or 'off'")
    return int(raw)
