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
| AVNAV_STALL_FACTOR | 10 | a run is stalled after this many update times without moving |
| AVNAV_STALL_FLOOR_S | 120 | ... and never sooner than this many seconds (stalls.py) |
| AVNAV_STALL_KILL_S | 1800 | a run stalled this long is stopped (killed if need be), re-queued |
| AVNAV_NOTIFY | (unset) | apprise URLs or http(s):// webhooks, comma list (notify.py) |
| AVNAV_PUBLIC_URL | http://127.0.0.1:8000 | the dashboard's address, for notifications' links |
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

DEFAULT_DATABASE_URL = "sqlite:///./experiments.db"
DEFAULT_PUBLIC_URL = "http://127.0.0.1:8000"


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
    # Run health (issue 44): when a running run counts as stalled, and when it is restarted.
    stall_factor: float = 10.0
    stall_floor_s: float = 120.0
    stall_kill_s: float = 1800.0
    # Where finished / failed / stalled events go (apprise URLs, http(s) webhooks), and the
    # dashboard's address their links point to.
    notify: tuple[str, ...] = ()
    public_url: str = DEFAULT_PUBLIC_URL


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
        stall_factor=_float("AVNAV_STALL_FACTOR", 10.0),
        stall_floor_s=_float("AVNAV_STALL_FLOOR_S", 120.0),
        stall_kill_s=_float("AVNAV_STALL_KILL_S", 1800.0),
        notify=_urls("AVNAV_NOTIFY"),
        public_url=_public_url("AVNAV_PUBLIC_URL"),
    )


def _urls(name: str) -> tuple[str, ...]:
    """A comma list of URLs, each with a scheme (what they are is checked by notify.targets,
    which knows apprise's)."""
    urls = tuple(u.strip() for u in os.environ.get(name, "").split(",") if u.strip())
    for url in urls:
        if "://" not in url:
            raise ValueError(f"{name}: {url[:60]!r} is not a URL (expected scheme://...)")
    return urls


def _public_url(name: str) -> str:
    raw = (os.environ.get(name) or DEFAULT_PUBLIC_URL).strip().rstrip("/")
    if not raw.startswith(("http://", "https://")):
        raise ValueError(f"{name}={raw!r} must start with http:// or https://")
    return raw


def _port(name: str, default: int) -> int | None:
    raw = (os.environ.get(name) or "").strip().lower()
    if raw == "":
        return default
    if raw == "off":
        return None
    if not raw.isdigit() or int(raw) > 65535:
        raise ValueError(f"{name}={raw!r} is not a port number (0-65535) or 'off'")
    return int(raw)
