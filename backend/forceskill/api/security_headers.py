"""Security headers on every HTTP response: a strict Content-Security-Policy, nosniff, referrers.

The pages run only scripts served from this origin (no inline script, no eval), so a value
that slips into the markup cannot execute. JSON and other responses get a deny-all policy.
The /docs and /redoc pages (:mod:`forceskill.api.api_docs`) carry an inline script and load
their bundles from this origin; they get a policy that allows exactly those scripts by hash.
"""

from __future__ import annotations

import base64
import hashlib
import re
from collections.abc import Iterable

from fastapi import FastAPI
from starlette.datastructures import MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send

# 'self' covers same-origin ws:/wss: for the live sockets (CSP Level 3).
# style-src needs 'unsafe-inline' for plotly.js: it injects its stylesheet as a <style> element
# (Lib.addStyleRule), which a hash cannot cover because the rules are built at run time.
PAGE_POLICY = "; ".join(
    (
        "default-src 'self'",
        "script-src 'self'",
        "style-src 'self' 'unsafe-inline'",
        "img-src 'self' data: blob:",
        "font-src 'self'",
        "connect-src 'self'",
        "object-src 'none'",
        "base-uri 'none'",
        "form-action 'self'",
        "frame-ancestors 'none'",
    )
)
OTHER_POLICY = "default-src 'none'; base-uri 'none'; frame-ancestors 'none'"
COMMON_HEADERS = {
    "x-content-type-options": "nosniff",
    "referrer-policy": "same-origin",
    "x-frame-options": "DENY",
    "cross-origin-opener-policy": "same-origin",
}
_INLINE_SCRIPT = re.compile(r"<script>(.*?)</script>", re.DOTALL)


def _script_hashes(html: str) -> str:
    digests = (hashlib.sha256(block.encode()).digest() for block in _INLINE_SCRIPT.findall(html))
    return "".join(f" 'sha256-{base64.b64encode(d).decode()}'" for d in digests)


def docs_policy(html: str) -> str:
    """The policy of a docs page: its inline scripts by hash, its bundles from this origin.

    Styles need ``'unsafe-inline'`` (with no hash beside it, which would void it): ReDoc's
    styled-components inject ``<style>`` elements built at run time, as plotly.js does on the
    pages; styles cannot run script.
    """
    return "; ".join(
        (
            "default-src 'self'",
            f"script-src 'self'{_script_hashes(html)}",
            "style-src 'self' 'unsafe-inline'",
            "img-src 'self' data:",
            "connect-src 'self'",
            "worker-src blob:",
            "object-src 'none'",
            "base-uri 'none'",
            "frame-ancestors 'none'",
        )
    )


def _apply(message: Message, policy: str | None) -> None:
    headers = MutableHeaders(scope=message)
    for name, value in COMMON_HEADERS.items():
        headers.setdefault(name, value)
    if policy is None:
        html = headers.get("content-type", "").startswith("text/html")
        policy = PAGE_POLICY if html else OTHER_POLICY
    headers.setdefault("content-security-policy", policy)


class SecurityHeaders:
    """Pure ASGI middleware (streams and WebSockets pass through untouched)."""

    def __init__(self, app: ASGIApp, docs_paths: Iterable[str] = ()) -> None:
        self.app = app
        self.docs_paths = frozenset(docs_paths)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
        elif scope["path"] in self.docs_paths:
            await self._docs(scope, receive, send)
        else:

            async def send_with_headers(message: Message) -> None:
                if message["type"] == "http.response.start":
                    _apply(message, None)
                await send(message)

            await self.app(scope, receive, send_with_headers)

    async def _docs(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Buffer the (small, generated) docs page to hash its inline blocks."""
        messages: list[Message] = []

        async def collect(message: Message) -> None:
            messages.append(message)

        await self.app(scope, receive, collect)
        body = b"".join(m.get("body", b"") for m in messages if m["type"] == "http.response.body")
        for message in messages:
            if message["type"] == "http.response.start":
                _apply(message, docs_policy(body.decode("utf-8", "replace")))
            await send(message)


def install_security_headers(app: FastAPI, docs_paths: Iterable[str]) -> None:
    """Register the middleware outermost, with the docs pages whose inline blocks it hashes."""
    app.add_middleware(SecurityHeaders, docs_paths=list(docs_paths))
