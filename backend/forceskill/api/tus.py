"""The tus 1.0 envelope of /api/v1/uploads: ``Tus-Resumable`` on every response (``Tus-Version``
too on a 412), and the route dependency refusing a request without a supported
``Tus-Resumable`` (412), checked after the route's scope.

Pure ASGI, so the headers are also on error responses made by the error handlers.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import Depends, Header
from starlette.datastructures import Headers, MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from forceskill.services.errors import DomainError
from forceskill.services.media.uploads import TUS_VERSION

OFFSET_STREAM = "application/offset+octet-stream"
"""The content type of a tus PATCH body."""

UPLOADS_PATH = "/api/v1/uploads"


def is_upload_path(path: str) -> bool:
    return path == UPLOADS_PATH or path.startswith(UPLOADS_PATH + "/")


def tus_patch(scope: Scope) -> bool:
    """A tus PATCH of an upload (its content type ``application/offset+octet-stream``): its
    route streams the body to disk, bounded by the upload. Any other body keeps the site's
    body limit, so nothing outside the route (the JSON guard) buffers an unbounded one."""
    content_type = Headers(scope=scope).get("content-type", "")
    return (
        scope["method"] == "PATCH"
        and is_upload_path(scope["path"])
        and content_type.split(";", 1)[0].strip().lower() == OFFSET_STREAM
    )


class TusEnvelope:
    """Add ``Tus-Resumable`` to every uploads response."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or not is_upload_path(scope["path"]):
            await self.app(scope, receive, send)
            return

        async def send_with_version(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(scope=message)
                headers["Tus-Resumable"] = TUS_VERSION
                if message["status"] == TusVersionMismatch.status_code:
                    headers["Tus-Version"] = TUS_VERSION
            await send(message)

        await self.app(scope, receive, send_with_version)


class TusVersionMismatch(DomainError):
    """A request without ``Tus-Resumable: 1.0.0``."""

    status_code = 412
    code = "tus_version"


def _check_version(tus_resumable: Annotated[str | None, Header()] = None) -> None:
    if tus_resumable != TUS_VERSION:
        raise TusVersionMismatch(f"send Tus-Resumable: {TUS_VERSION} (the one version served)")


def tus_resumable() -> Any:
    """The route dependency refusing another tus version (put after the route's scope)."""
    return Depends(_check_version)
