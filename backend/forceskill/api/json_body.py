"""JSON request bodies checked before FastAPI parses them: UTF-8 only (RFC 8259 8.1), nested at
most ``MAX_DEPTH`` levels. Anything else is a 422 with the error body, and nothing runs.

FastAPI's own parser accepted UTF-16 and UTF-32 (``json.loads`` guesses the encoding of bytes)
and answered a nesting past the interpreter's recursion limit with its generic "error parsing
the body". Our bodies are at most a few levels deep (an export document: 5), so 64 is generous.
"""

from __future__ import annotations

import re

from starlette.datastructures import Headers
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from forceskill.api.errors import error_response

MAX_DEPTH = 64
# a JSON string (escapes included) or one bracket: strings are skipped, brackets counted
_TOKENS = re.compile(rb'"(?:[^"\\]|\\.)*"|[\[\]{}]', re.DOTALL)
_OPENING = frozenset(b"[{")


def is_json(content_type: str | None) -> bool:
    """Whether FastAPI reads a body of this type as JSON (it does when none is given, too)."""
    if not content_type:
        return True
    media = content_type.split(";", 1)[0].strip().lower()
    subtype = media.removeprefix("application/")
    return subtype != media and (subtype == "json" or subtype.endswith("+json"))


def json_problem(body: bytes) -> str | None:
    """Why ``body`` is refused as JSON (not UTF-8, nested too deep), or None."""
    try:
        body.decode("utf-8")
    except UnicodeDecodeError as exc:
        return f"the JSON body is not UTF-8 text (byte {exc.start})"
    depth = 0
    for token in _TOKENS.finditer(body):
        first = token.group()[0]
        if first in _OPENING:
            depth += 1
            if depth > MAX_DEPTH:
                return f"the JSON body is nested more than {MAX_DEPTH} levels deep"
        elif first != ord('"'):
            depth -= 1
    return None


class JsonBodyGuard:
    """Pure ASGI: read a JSON body (bounded by ``BodyLimit`` outside), refuse it or pass it on."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or not is_json(Headers(scope=scope).get("content-type")):
            await self.app(scope, receive, send)
            return
        chunks: list[bytes] = []
        while True:
            message = await receive()
            if message["type"] != "http.request":  # the client left: let the app see it
                await self.app(scope, _replay([message], receive), send)
                return
            chunks.append(message.get("body", b""))
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        if body and (problem := json_problem(body)) is not None:
            await error_response(422, "validation_error", f"invalid request: {problem}")(
                scope, receive, send
            )
            return
        whole = {"type": "http.request", "body": body, "more_body": False}
        await self.app(scope, _replay([whole], receive), send)


def _replay(messages: list[Message], receive: Receive) -> Receive:
    """A receive giving ``messages`` first, then the client's own (a disconnect)."""
    pending = list(messages)

    async def replayed() -> Message:
        return pending.pop(0) if pending else await receive()

    return replayed
