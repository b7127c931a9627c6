"""Request body limit as pure ASGI middleware: bytes are counted as they stream in.

A declared ``Content-Length`` over the limit is refused before the body is read; a chunked (or
under-declared) body is refused with 413 as soon as the running count passes the limit, and the
rest is never read, so no request can make the server hold more than the limit in memory.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable

from starlette.datastructures import Headers
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from forceskill.api.errors import error_response


class BodyTooLarge(Exception):
    """Raised from `receive` inside the app once the body passed the limit."""


class BodyLimit:
    """Answer 413 with the error body once a request body exceeds `max_bytes`."""

    def __init__(
        self, app: ASGIApp, max_bytes: int, streamed: Callable[[Scope], bool] = lambda _: False
    ) -> None:
        self.app = app
        self.max_bytes = max_bytes
        self.streamed = streamed
        """Requests whose route streams its body to disk under a bound of its own (a tus PATCH,
        bounded by the upload's declared length): not counted here."""

    def _refusal(self) -> ASGIApp:
        return error_response(
            413,
            "payload_too_large",
            f"the request body exceeds {self.max_bytes} bytes; split the upload",
        )

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or self.streamed(scope):
            await self.app(scope, receive, send)
            return
        length = Headers(scope=scope).get("content-length")
        if length is not None and length.isdigit() and int(length) > self.max_bytes:
            await self._refusal()(scope, receive, send)
            return
        received = 0
        exceeded = False
        started = False

        async def counting_receive() -> Message:
            nonlocal received, exceeded
            if exceeded:
                raise BodyTooLarge
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_bytes:
                    exceeded = True
                    raise BodyTooLarge
            return message

        async def guarded_send(message: Message) -> None:
            # Once the limit is passed, whatever the app makes of the failed read (a 400 for a
            # body it could not parse, a 500) is replaced by the one 413 below.
            nonlocal started
            if exceeded:
                return
            started = started or message["type"] == "http.response.start"
            await send(message)

        with contextlib.suppress(BodyTooLarge):
            await self.app(scope, counting_receive, guarded_send)
        if exceeded and not started:
            await self._refusal()(scope, receive, send)
