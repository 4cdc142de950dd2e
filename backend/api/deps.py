"""What every router needs: the store, the settings, and the token check for mutating calls."""

from __future__ import annotations

import hmac
from pathlib import Path as PathLib
from typing import Annotated

from fastapi import Depends, HTTPException, Path, Request

from ..settings import Settings
from ..store import Store


def get_store(request: Request) -> Store:
    return request.app.state.store


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def require_token(request: Request, settings: Settings = Depends(get_settings)) -> None:
    """With AVNAV_TOKEN set, a mutating call must carry it (``Authorization: Bearer <token>``)."""
    if settings.token is None:
        return
    header = request.headers.get("authorization", "")
    given = header.removeprefix("Bearer ").strip() if header.startswith("Bearer ") else ""
    given = given or request.headers.get("x-avnav-token", "")
    if not given or not hmac.compare_digest(given.encode(), settings.token.encode()):
        raise HTTPException(
            401,
            "this server needs its token (AVNAV_TOKEN) for changes: "
            "send 'Authorization: Bearer <token>'",
            headers={"WWW-Authenticate": "Bearer"},
        )


def not_found(what: str, key) -> HTTPException:
    return HTTPException(404, f"{what} {key} does not exist")


# The largest id (or offset) a request may name: the database stores 64-bit integers, so an
# absurd id is a 404 or 422, never an overflow deep in a driver.
MAX_ID = 2**62
RunId = Annotated[int, Path(ge=0, le=MAX_ID, description="run id")]


def check_client_configs(configs, settings: Settings) -> None:
    """Configs from API clients name no paths outside AVNAV_DATA (``soundspaces:<root>``)."""
    from trainer.config import ConfigError

    root = settings.data_dir.resolve()
    for config in configs:
        if config.dataset.startswith("soundspaces:"):
            path = PathLib(config.dataset.removeprefix("soundspaces:")).resolve()
            if not path.is_relative_to(root):
                message = f"SoundSpaces data must lie inside AVNAV_DATA ({root})"
                raise ConfigError(f"dataset: {message}", [("dataset", message)])
