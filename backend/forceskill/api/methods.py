"""The 405 for a wrong method, with ``Allow`` naming every method of the path, before routing.

Starlette's router names only the first route whose path matches (one path is often several
routes: GET and POST), and a literal path that also fits another route's parameter (GET
``/references/builds`` against GET ``/references/{reference_id}``) reaches that route and fails
its validation or authentication instead. This pure ASGI layer looks the path up among every
route's path, the most literal first, and answers a method the path does not have with 405 and
the path's methods; anything else goes on to the router unchanged.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from fastapi import routing
from starlette.types import ASGIApp, Receive, Scope, Send

from forceskill.api.errors import error_response


@dataclass(frozen=True)
class PathMethods:
    """One path template of the app and every method its routes answer."""

    pattern: re.Pattern[str]
    methods: frozenset[str]


def _pattern(template: str) -> re.Pattern[str]:
    """The regex of a path template: each ``{name}`` matches one segment."""
    return re.compile("[^/]+".join(map(re.escape, re.split(r"\{[^/}]+\}", template))) + "$")


def path_methods(routes: list[object]) -> list[PathMethods]:
    """Every HTTP route's path with its methods, paths with fewer parameters first."""
    methods: dict[str, set[str]] = {}
    for context in routing.iter_route_contexts(routes):  # type: ignore[arg-type]
        if context.methods and ":path}" not in context.path:
            methods.setdefault(context.path_format, set()).update(context.methods)
    ordered = sorted(methods.items(), key=lambda item: item[0].count("{"))
    return [PathMethods(_pattern(path), frozenset(names)) for path, names in ordered]


class MethodGate:
    """Pure ASGI: a method the request's path does not have is a 405 with ``Allow``."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app
        self.paths: list[PathMethods] | None = None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            if self.paths is None:  # every route is included by the first request
                self.paths = path_methods(scope["app"].routes)
            path = scope["path"]
            found = next((p for p in self.paths if p.pattern.match(path)), None)
            if found is not None and scope["method"] not in found.methods:
                response = error_response(405, "method_not_allowed", "Method Not Allowed")
                response.headers["Allow"] = ", ".join(sorted(found.methods))
                await response(scope, receive, send)
                return
        await self.app(scope, receive, send)
