"""Live push of a trial to browsers: samples at display rate, incisions, warnings, completion.

Browsers authenticate with their session cookie from the same origin, other clients with the
``Authorization`` header (never a token in the URL); the socket closes with 4401 when that
credential ends, and with 4404 (as a missing trial) once the caller may no longer see the trial
(:mod:`forceskill.api.sockets`).
"""

from __future__ import annotations

from functools import partial

from fastapi import APIRouter, WebSocket
from starlette.concurrency import run_in_threadpool

from forceskill.api import sockets
from forceskill.api.routers.ingest import live_hub
from forceskill.services import ingest
from forceskill.services.accounts.access import Principal
from forceskill.services.errors import NotFound
from forceskill.services.ingest.live import Subscription
from forceskill.services.ingest.pipeline import MAX_SEQ

router = APIRouter(prefix="/live", tags=["live"])

CLIENT_MESSAGE_BYTES = 4096
"""Longest message a browser may send on a live socket (it needs to send none)."""


async def _pump(subscription: Subscription, websocket: WebSocket) -> None:
    while True:
        await sockets.send(websocket, await subscription.get())


async def _drain(websocket: WebSocket) -> None:
    """Read (and ignore) what the client sends, to notice when it goes away."""
    while True:
        await sockets.receive_text(websocket, CLIENT_MESSAGE_BYTES)


async def _live(
    websocket: WebSocket, subscription: Subscription, principal: Principal, trial_id: int
) -> None:
    if not 1 <= trial_id <= MAX_SEQ:
        raise NotFound(f"no trial with id {trial_id}")
    hello = await run_in_threadpool(
        ingest.live_snapshot, websocket.app.state.session_factory, principal, trial_id
    )
    subscription.withhold_force = hello["feedback"]["withheld"]
    await sockets.send(websocket, hello)
    outcome = await sockets.first_to_finish(_pump(subscription, websocket), _drain(websocket))
    if outcome.error is not None:
        raise outcome.error  # why it ended (the client left, a message too large, ...)


@router.websocket("/trials/{trial_id}")
async def live_trial(websocket: WebSocket, trial_id: int) -> None:
    """First a ``hello`` snapshot, then the trial's live messages until the client leaves."""
    opened = await sockets.open_socket(websocket, allow_cookie=True, scope="read")
    if opened is None:
        return
    principal, credential = opened
    hub = live_hub(websocket.app)
    subscription = hub.subscribe(trial_id)
    try:
        await sockets.run_guarded(
            websocket,
            credential,
            _live(websocket, subscription, principal, trial_id),
            access=partial(ingest.ensure_still_visible, trial_ids=(trial_id,), scope="read"),
        )
    finally:
        hub.unsubscribe(subscription)
