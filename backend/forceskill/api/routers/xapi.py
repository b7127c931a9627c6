"""The xAPI outbox's status (admins), and the sender the router's lifespan runs while the server
serves (when FORCESKILL_XAPI_ENDPOINT is set)."""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator
from dataclasses import asdict

from fastapi import APIRouter, FastAPI
from starlette.concurrency import run_in_threadpool

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.schemas.xapi import OutboxStatusRead
from forceskill.services.xapi.config import current
from forceskill.services.xapi.sender import XapiSender
from forceskill.services.xapi.status import outbox_status

STOP_TIMEOUT_S = 15.0


@contextlib.asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    config = current()
    if config is None:
        yield
        return
    sender = XapiSender(app.state.session_factory, config)
    sender.start()
    try:
        yield
    finally:
        await run_in_threadpool(sender.stop, STOP_TIMEOUT_S)


router = APIRouter(prefix="/xapi", tags=["xapi"], lifespan=_lifespan)


@router.get("/outbox", response_model=OutboxStatusRead, dependencies=[require_scope("admin")])
def read_outbox(principal: CurrentPrincipal, session: DbSession) -> OutboxStatusRead:
    """How many statements wait for the LRS, were acknowledged or were refused, and why the
    oldest waiting one was not delivered yet."""
    return OutboxStatusRead(**asdict(outbox_status(session, principal)))
