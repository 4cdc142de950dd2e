"""What every router needs: the store, the settings, and the token check for mutating calls."""

from __future__ import annotations

import hmac
from collections.abc import Sequence
from typing import Annotated

from fastapi import Depends, HTTPException, Path, Request
from pydantic import StringConstraints

from ..ingest import MAX_KEY  # the metric_points key column
from ..inputs import check_data_folder
from ..settings import Settings
from ..store import Store


def get_store(request: Request) -> Store:
    return request.app.state.store


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def bearer_token(authorization: str) -> str:
    """The token of an ``Authorization: Bearer <token>`` header ('' for any other): the scheme
    is case-insensitive (RFC 9110 section 11.1), so 'bearer' and 'BEARER' are the same."""
    scheme, _, token = authorization.strip().partition(" ")
    return token.strip() if scheme.lower() == "bearer" else ""


def require_token(request: Request, settings: Settings = Depends(get_settings)) -> None:
    """With AVNAV_TOKEN set, a mutating call must carry it (``Authorization: Bearer <token>``)."""
    if settings.token is None:
        return
    given = bearer_token(request.headers.get("authorization", ""))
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
# absurd id is a 404 or 422, never an overflow deep in a driver. 10^18, not 2^62: a JSON float
# says it exactly, while 2^62 as a float reads back as 4611686018427388000, past the limit.
MAX_ID = 10**18
RunId = Annotated[int, Path(ge=0, le=MAX_ID, description="run id")]

# Patterns the OpenAPI document states and validation enforces as written: ASCII classes only
# (JSON Schema's, Python's and Rust's regex engines agree on those), ids of at most 18 digits
# (under MAX_ID, so a matching id is never out of range).
ID = "[0-9]{1,18}"
# A stream's cursor, ``<point id>.<episode id>.<status>`` (events.py), or nothing.
CURSOR = rf"^({ID}\.{ID}\.[a-z]*)?$"


def id_list(most: int) -> str:
    """'3,7,9': 1 to ``most`` comma-separated ids, nothing else (no blanks, no spaces)."""
    return rf"^{ID}(,{ID}){{0,{most - 1}}}$"


def check_client_configs(configs, settings: Settings) -> None:
    """Configs from API clients name no paths outside AVNAV_DATA (``soundspaces:<root>``)."""
    for config in configs:
        check_data_folder(config, settings.data_dir)


# Metric keys in a query. `keys=a,b` reads well in a link, but a key may hold a comma or a
# space (any script logs what it likes; a TensorBoard tag "Train/Episode Reward" is stored as
# it is): `key=...` once per key takes any stored key.
MAX_KEYS = 32  # keys a request may name (a run page asks for its panels' keys in one)
# Any text but NUL, which Postgres' text cannot hold (a query could send %00).
MetricKey = Annotated[
    str, StringConstraints(min_length=1, max_length=MAX_KEY, pattern=r"^[^\x00]+$")
]


def named_keys(
    keys: str | None, key: list[str], most: int, default: Sequence[str] = ()
) -> list[str]:
    """The keys a request names, ``keys`` (comma-separated) then each ``key``, once each: 1 to
    ``most`` of them (``default`` when it names none); a conflict (409) otherwise."""
    names = list(dict.fromkeys([*(keys.split(",") if keys else []), *key])) or list(default)
    if not names:
        raise HTTPException(
            409, "name the metric keys: keys=a,b, or key=... once per key (any key, commas too)"
        )
    if len(names) > most:
        raise HTTPException(409, f"{len(names)} metric keys: at most {most} in one request")
    return names
