"""How the client reaches the store: a server's HTTP API, or the local database directly.

Both offer the same three calls, with the server API's meaning (backend/api/routers/client.py):
``open`` a run by its key, ``log`` points and episodes (idempotent by key and step; the answer
is also the heartbeat's: whether the dashboard asked the run to stop) and ``finish`` it.
``Unreachable`` means "try again later" (the server is down, restarting, or overloaded); a
``Refused`` request will not succeed by retrying it (a wrong token, a deleted run).
Only the standard library here: a cluster node needs nothing else to log.
"""

from __future__ import annotations

import json
import os
import urllib.error
import urllib.request
from typing import Any


class Unreachable(OSError):
    """The store cannot be reached now; what was sent is spooled and sent again later."""


class Refused(RuntimeError):
    """The store refused the request, and would refuse it again (the message says why)."""

    def __init__(self, message: str, status: int | None = None):
        super().__init__(message)
        self.status = status


class HttpTransport:
    """The server's API at ``url`` (with its token, when it has one)."""

    def __init__(self, url: str, token: str | None = None, timeout: float = 15.0):
        self.url = url.rstrip("/")
        self.timeout = timeout
        self.headers = {
            "Content-Type": "application/json",
            # Mutating calls need JSON or this header (the server's cross-site guard).
            "X-AVNav-Client": "python",
        }
        if token:
            self.headers["Authorization"] = f"Bearer {token}"

    def describe(self) -> str:
        return self.url

    def _post(self, path: str, body: dict) -> dict:
        data = json.dumps(body, allow_nan=False).encode()
        request = urllib.request.Request(self.url + path, data, self.headers, method="POST")
        try:
            with urllib.request.urlopen(request, timeout=self.timeout) as response:
                return json.loads(response.read())
        except urllib.error.HTTPError as exc:
            try:
                detail = json.loads(exc.read()).get("detail", exc.reason)
            except (ValueError, AttributeError, OSError):
                detail = exc.reason
            if exc.code in (408, 429) or exc.code >= 500:
                raise Unreachable(f"{self.url} answered {exc.code}: {detail}") from None
            raise Refused(f"{self.url} refused {path} ({exc.code}): {detail}", exc.code) from None
        except (urllib.error.URLError, OSError, ValueError) as exc:
            # ValueError: a reply cut short (the server stopped mid-answer); OSError: refused,
            # reset, timed out.
            reason = getattr(exc, "reason", exc)
            raise Unreachable(f"{self.url} cannot be reached ({reason})") from None

    def open(self, spec: dict) -> dict:
        return self._post("/api/client/runs", spec)

    def log(self, run_id: int, body: dict) -> dict:
        return self._post(f"/api/runs/{run_id}/log", body)

    def finish(self, run_id: int, body: dict) -> dict:
        return self._post(f"/api/runs/{run_id}/finish", body)


class LocalTransport:
    """The database this machine's dashboard uses ($AVNAV_DATABASE_URL, else ./experiments.db),
    written directly with the server's own code (so it needs AVNAV Lab's backend installed)."""

    def __init__(self, database_url: str | None = None):
        try:
            from backend.api.routers import client  # the same checks as the API's
            from backend.store import Store
        except ImportError as exc:
            raise Refused(
                f"no server given (url=None, AVNAV_URL unset) and AVNAV Lab's backend is not "
                f"installed here to write the local database ({exc}): set AVNAV_URL to a server"
            ) from None
        from backend.settings import load_settings

        self._client = client
        url = database_url or os.environ.get("AVNAV_DATABASE_URL") or load_settings().database_url
        self.store = Store(url)

    def describe(self) -> str:
        return self.store.url

    def _call(self, fn, *args) -> dict:
        from fastapi import HTTPException
        from pydantic import ValidationError

        from backend.db import StoreError

        try:
            out = fn(*args)
        except StoreError as exc:
            raise Unreachable(str(exc)) from None
        except HTTPException as exc:
            raise Refused(str(exc.detail), exc.status_code) from None
        except ValidationError as exc:
            raise Refused(str(exc), 422) from None
        return out.model_dump(mode="json")

    def open(self, spec: dict) -> dict:
        c = self._client
        return self._call(lambda: c.open_client_run(c.ClientRunIn(**spec), self.store))

    def log(self, run_id: int, body: dict) -> dict:
        c = self._client
        return self._call(lambda: c.log_to_run(run_id, c.LogIn(**body), self.store))

    def finish(self, run_id: int, body: dict) -> dict:
        c = self._client
        return self._call(lambda: c.finish_run(run_id, c.FinishIn(**body), self.store))


def transport(url: str | None, token: str | None) -> HttpTransport | LocalTransport:
    """A server (``url``, else $AVNAV_URL) or, without one, the local database."""
    url = url or os.environ.get("AVNAV_URL")
    token = token or os.environ.get("AVNAV_TOKEN")
    return HttpTransport(url, token) if url else LocalTransport()


def to_json(value: Any) -> Any:
    """numpy arrays and scalars (and anything with ``tolist``) as plain JSON values."""
    tolist = getattr(value, "tolist", None)
    return tolist() if callable(tolist) else value
