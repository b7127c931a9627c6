"""Media: a trial's video with HTTP Range (206, 416) and its poster frame, private to those
who may read the trial."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header, Request
from fastapi.responses import Response, StreamingResponse
from starlette.concurrency import iterate_in_threadpool

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.errors import error_response
from forceskill.services.media import serving
from forceskill.services.media.serving import RangeNotSatisfiable

router = APIRouter(prefix="/media", tags=["media"])

PRIVATE = "private, max-age=3600"


def _stream(request: Request, served: serving.Served) -> StreamingResponse:
    store = request.app.state.media_store
    length = served.end - served.start + 1
    headers = {
        "Accept-Ranges": "bytes",
        "Cache-Control": PRIVATE,
        "Content-Length": str(length),
        "ETag": f'"{served.sha256}"',
    }
    if served.partial:
        headers["Content-Range"] = f"bytes {served.start}-{served.end}/{served.size}"
    return StreamingResponse(
        iterate_in_threadpool(store.read(served.key, served.start, served.end)),
        status_code=206 if served.partial else 200,
        media_type=served.content_type,
        headers=headers,
    )


@router.get(
    "/trials/{trial_id}/video",
    response_class=StreamingResponse,
    dependencies=[require_scope("read")],
)
def trial_video(
    trial_id: int,
    request: Request,
    principal: CurrentPrincipal,
    session: DbSession,
    range_: Annotated[str | None, Header(alias="Range")] = None,
) -> Response:
    """The trial's video; ``Range: bytes=a-b`` gets 206 with ``Content-Range``."""
    store = request.app.state.media_store
    try:
        served = serving.video(session, principal, store, trial_id, range_)
    except RangeNotSatisfiable as exc:
        response = error_response(416, exc.code, exc.message)
        response.headers["Content-Range"] = f"bytes */{exc.size}"
        return response
    return _stream(request, served)


@router.get(
    "/trials/{trial_id}/poster",
    response_class=Response,
    dependencies=[require_scope("read")],
)
def trial_poster(
    trial_id: int, request: Request, principal: CurrentPrincipal, session: DbSession
) -> Response:
    """The first frame of the trial's video, as a JPEG."""
    served = serving.poster(session, principal, trial_id)
    store = request.app.state.media_store
    size = store.size(served.key) or 0
    body = b"".join(store.read(served.key, 0, size - 1)) if size else b""
    return Response(body, media_type="image/jpeg", headers={"Cache-Control": PRIVATE})
