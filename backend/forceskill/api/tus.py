"""The tus 1.0 envelope of /api/v1/uploads: ``Tus-Resumable`` on every response, and a request
without a supported ``Tus-Resumable`` (OPTIONS aside) refused with 412 and ``Tus-Version``.

Pure ASGI, so the header is also on error responses made by the error handlers.
"""

from __future__ import annotations

from starlette.datastructures import Headers, MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from forceskill.api.errors import error_response
from forceskill.services.media.uploads import TUS_VERSION

UPLOADS_PATH = "/api/v1/uploads"


def is_upload_path(path: str) -> bool:
    return path == UPLOADS_PATH or path.startswith(UPLOADS_PATH + "/")


def tus_patch(scope: Scope) -> bool:
    """A PATCH of an upload: its route streams the body to disk, bounded by the upload."""
    return scope["method"] == "PATCH" and is_upload_path(scope["path"])


class TusEnvelope:
    """Add ``Tus-Resumable`` to every uploads response; refuse other protocol versions."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or not is_upload_path(scope["path"]):
            await self.app(scope, receive, send)
            return

        async def send_with_version(message: Message) -> None:
            if message["type"] == "http.response.start":
                MutableHeaders(scope=message)["Tus-Resumable"] = TUS_VERSION
            await send(message)

        version = Headers(scope=scope).get("tus-resumable")
        if scope["method"] != "OPTIONS" and version != TUS_VERSION:
            response = error_response(
                412, "tus_version", f"send Tus-Resumable: {TUS_VERSION} (the one version served)"
            )
            response.headers["Tus-Version"] = TUS_VERSION
            await response(scope, receive, send_with_version)
            return
        await self.app(scope, receive, send_with_version)
