"""Which methods a path has, said by the routes themselves: OPTIONS, and the methods it lacks.

Without this, a method no route of a path takes fell through to the dashboard's static files,
which answered ``405 Allow: GET, HEAD`` whatever the path's methods (OPTIONS too), and an
unknown path under /api got the dashboard's plain-text 404. So, as ASGI middleware inside the
request guard (which still checks the Host first):

- OPTIONS on a path some route has is a 204 whose ``Allow`` lists that path's methods;
- another method the path lacks is a 405 with the same ``Allow`` (RFC 9110 section 15.5.6);
- a path under /api that no route has is a JSON 404.

OPTIONS carries no ``Access-Control-*`` header: a CORS preflight from another site still gets
no consent (api/guard.py).
"""

from __future__ import annotations

from starlette.responses import JSONResponse, Response
from starlette.routing import Match, Mount, Router

METHODS = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE")


def path_methods(router: Router, scope) -> frozenset[str]:
    """The methods some route takes at this request's path: each asked of the routes as the
    router would (the dashboard's catch-all mount left out); empty for none."""
    routes = [r for r in router.routes if not isinstance(r, Mount)]
    return frozenset(
        method
        for method in METHODS
        if any(r.matches({**scope, "method": method})[0] == Match.FULL for r in routes)
    )


class AllowedMethods:
    def __init__(self, app, router: Router):
        self.app = app
        self.router = router

    async def __call__(self, scope, receive, send):
        answer = self._answer(scope) if scope["type"] == "http" else None
        if answer is None:
            return await self.app(scope, receive, send)
        await answer(scope, receive, send)

    def _answer(self, scope) -> Response | None:
        """What this middleware answers itself; None: the route (or the dashboard) answers."""
        path, method = scope["path"], scope["method"]
        methods = path_methods(self.router, scope)
        if not methods:
            if path == "/api" or path.startswith("/api/"):
                return JSONResponse({"detail": f"no API path {path}"}, status_code=404)
            return None  # the dashboard's files
        allow = ", ".join(sorted(methods | {"OPTIONS"}))
        if method == "OPTIONS":
            return Response(status_code=204, headers={"Allow": allow})
        if method not in methods:
            detail = f"{path} has no {method}: it allows {allow}"
            return JSONResponse({"detail": detail}, status_code=405, headers={"Allow": allow})
        return None
