"""Cross-site request protection: which hosts the API answers, and who may change things.

Without a token (the laptop default) any web page the user opens could otherwise reach the API
on 127.0.0.1: a plain HTML form can POST to ``/api/runs/N/cancel`` (forms need no script and no
permission), and a DNS-rebinding page can read everything and post JSON under its own host
name. So, as ASGI middleware in front of every route:

- the ``Host`` header must name a host the server was bound to (for a loopback address:
  localhost, 127.0.0.1, ::1) or one in ``AVNAV_ALLOWED_HOSTS``; a server bound to every
  address (0.0.0.0) answers any host unless ``AVNAV_ALLOWED_HOSTS`` lists them (it needs a
  token anyway);
- a mutating request (anything but GET, HEAD, OPTIONS) is refused when the browser says it is
  cross-site (``Sec-Fetch-Site``) or its ``Origin`` is not this server, and it must send
  ``Content-Type: application/json`` or an ``X-AVNav-Client`` header: neither can be sent by a
  form, nor cross-site by a script without the server's CORS consent (which it never gives).
"""

from __future__ import annotations

from urllib.parse import urlsplit

from starlette.datastructures import Headers
from starlette.responses import JSONResponse

SAFE_METHODS = ("GET", "HEAD", "OPTIONS")
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")
WILDCARDS = ("0.0.0.0", "::", "")
CLIENT_HEADER = "x-avnav-client"


def is_loopback(host: str) -> bool:
    """localhost, ::1 or any 127.x address: reachable from this machine only."""
    host = _host_name(host)
    return host in LOOPBACK_NAMES or host.startswith("127.")


def allowed_hosts(bind_host: str, extra: tuple[str, ...] = ()) -> frozenset[str] | None:
    """Host names to answer (lower case, no port), or None for any."""
    bind = _host_name(bind_host)  # a wildcard ('0.0.0.0', '::', '') stays what it is
    if bind in WILDCARDS and not extra:
        return None
    names = {_host_name(n) for n in extra}
    if bind not in WILDCARDS:
        names.add(bind)
    if is_loopback(bind):
        names.update(LOOPBACK_NAMES)
    return frozenset(names)


def host_answered(host: str, hosts: frozenset[str] | None) -> bool:
    """A request's ``Host`` header names a host this server answers (``hosts``: allowed_hosts)."""
    return hosts is None or _host_name(host) in hosts


def foreign_origin(origin: str | None, host: str) -> bool:
    """A browser's ``Origin`` that is not the server it talks to (no Origin: not a browser's
    cross-site request, which always sends one)."""
    return origin is not None and urlsplit(origin).netloc.lower() != host.strip().lower()


def _host_name(host: str) -> str:
    """'example.org:8000' -> 'example.org'; '[::1]:8000' -> '::1'."""
    host = host.strip().lower()
    if host.startswith("["):
        return host[1:].split("]", 1)[0]
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


class RequestGuard:
    def __init__(self, app, hosts: frozenset[str] | None):
        self.app = app
        self.hosts = hosts

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = Headers(scope=scope)
        host = headers.get("host", "")
        problem = None
        if not host_answered(host, self.hosts):
            problem = (
                400,
                f"Host {host!r} is not one this server answers ({', '.join(sorted(self.hosts))});"
                " add it to AVNAV_ALLOWED_HOSTS if it is yours",
            )
        elif scope["method"] not in SAFE_METHODS:
            problem = self._mutation_problem(headers, host)
        if problem is None:
            return await self.app(scope, receive, send)
        status, detail = problem
        await JSONResponse({"detail": detail}, status_code=status)(scope, receive, send)

    @staticmethod
    def _mutation_problem(headers: Headers, host: str) -> tuple[int, str] | None:
        site = headers.get("sec-fetch-site", "")
        if site in ("cross-site", "same-site"):
            return 403, f"cross-site request refused (Sec-Fetch-Site: {site})"
        origin = headers.get("origin")
        if foreign_origin(origin, host):
            return 403, f"cross-origin request refused (Origin {origin!r}, Host {host!r})"
        media = headers.get("content-type", "").split(";", 1)[0].strip().lower()
        if media != "application/json" and CLIENT_HEADER not in headers:
            return 415, (
                "changes need 'Content-Type: application/json' (or an 'X-AVNav-Client' "
                "header), so that no HTML form on another site can send them"
            )
        return None
