"""Media: a trial's video with HTTP Range (206, 416) and its poster frame, private to those
who may read the trial; the sweep (the site's retention policy, expired uploads, orphans),
submitted by each server process once per period and on an admin's request."""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import AsyncIterator
from typing import Annotated

import anyio
from fastapi import APIRouter, FastAPI, Header, Request
from fastapi.responses import JSONResponse, Response, StreamingResponse
from sqlalchemy.orm import Session, sessionmaker
from starlette.concurrency import iterate_in_threadpool

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.error_responses import declare
from forceskill.api.errors import error_response
from forceskill.api.routers.jobs import accepted
from forceskill.api.schemas.media import ClockRead, SyncSet, TimelineRead, VideoRead
from forceskill.services.media import retention, serving, videos
from forceskill.services.media.serving import RangeNotSatisfiable
from forceskill.storage.base import utcnow
from forceskill.storage.engine import transaction
from forceskill.storage.models import UserRole
from forceskill.views import timeline
from forceskill.views.timeline import PlacedIncision

log = logging.getLogger(__name__)


def _submit_sweep(factory: sessionmaker[Session]) -> None:
    with transaction(factory) as session:
        retention.submit_sweep(session, utcnow())


async def _sweep_every_period(factory: sessionmaker[Session]) -> None:
    """Submit the sweep each period (the first one period after start)."""
    while True:
        await anyio.sleep(retention.SWEEP_PERIOD_S)
        try:
            await anyio.to_thread.run_sync(_submit_sweep, factory)
        except Exception:  # the next period tries again
            log.exception("could not submit the media sweep")


@contextlib.asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    async with anyio.create_task_group() as tasks:
        tasks.start_soon(_sweep_every_period, app.state.session_factory)
        yield
        tasks.cancel_scope.cancel()


router = APIRouter(prefix="/media", tags=["media"], lifespan=_lifespan)

PRIVATE = "private, max-age=3600"


def stream(request: Request, served: serving.Served) -> StreamingResponse:
    """A stored video (or its range) streamed from the store, privately cached."""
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


def unsatisfiable(exc: RangeNotSatisfiable) -> Response:
    """416 with the error body and ``Content-Range: bytes */size``."""
    response = error_response(416, exc.code, exc.message)
    response.headers["Content-Range"] = f"bytes */{exc.size}"
    return response


@router.get(
    "/trials/{trial_id}/video",
    response_class=StreamingResponse,
    dependencies=[require_scope("read")],
    responses={**declare(416), 206: {"description": "The range asked for"}},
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
        return unsatisfiable(exc)
    return stream(request, served)


@router.get(
    "/trials/{trial_id}/poster",
    response_class=Response,
    dependencies=[require_scope("read")],
)
def trial_poster(
    trial_id: int, request: Request, principal: CurrentPrincipal, session: DbSession
) -> Response:
    """The first frame of the trial's video, as a JPEG."""
    key = serving.poster(session, principal, trial_id)
    store = request.app.state.media_store
    size = store.size(key) or 0  # a poster is a few kilobytes: read whole
    body = b"".join(store.read(key, 0, size - 1)) if size else b""
    return Response(body, media_type="image/jpeg", headers={"Cache-Control": PRIVATE})


@router.post("/sweep", status_code=202, dependencies=[require_scope("admin")])
def sweep(principal: CurrentPrincipal, session: DbSession) -> JSONResponse:
    """Run the sweep now (the retention policy, expired uploads, orphaned parts)."""
    principal.require_role(UserRole.ADMIN)
    return accepted(retention.submit_sweep(session, utcnow(), principal))


@router.get("/clock", response_model=ClockRead, dependencies=[require_scope("read")])
def clock(response: Response) -> ClockRead:
    """The server's wall clock: the live page times round trips to it to map its own clock
    onto the server's (the video sync)."""
    response.headers["Cache-Control"] = "no-store"
    return ClockRead(server_time_s=time.time())


@router.put(
    "/trials/{trial_id}/sync", response_model=VideoRead, dependencies=[require_scope("write")]
)
def set_sync(
    trial_id: int, body: SyncSet, principal: CurrentPrincipal, session: DbSession
) -> VideoRead:
    """Set the video's offset from the force (and its estimated error); audited."""
    row = videos.set_sync(
        session, principal, trial_id, offset_s=body.offset_s, sync_error_s=body.sync_error_s
    )
    return VideoRead(**videos.video_view(row))


@router.get(
    "/trials/{trial_id}/timeline", response_model=TimelineRead, dependencies=[require_scope("read")]
)
def trial_timeline(trial_id: int, principal: CurrentPrincipal, session: DbSession) -> TimelineRead:
    """The force over trial time with each incision's start, peak, end and regime switches (the
    report's video-linked plot)."""
    placed, unplaced, fitted = videos.placed_incisions(session, principal, trial_id)
    incisions = [PlacedIncision.of(p) for p in placed]
    return TimelineRead(
        trial_id=trial_id,
        placed=len(placed),
        unplaced=unplaced,
        fitted=fitted,
        events=timeline.events(incisions),
        figure=timeline.timeline_figure(incisions),
    )
