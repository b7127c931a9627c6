"""Live push of a trial to browsers: samples at display rate, incisions, warnings, completion."""

from __future__ import annotations

import asyncio
import contextlib

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from starlette.concurrency import run_in_threadpool

from forceskill.api.routers.ingest import live_hub, refuse, websocket_principal
from forceskill.services import ingest
from forceskill.services.errors import DomainError
from forceskill.services.live import Subscription

router = APIRouter(prefix="/live", tags=["live"])


def _hello(websocket: WebSocket, trial_id: int) -> dict[str, object]:
    principal = websocket_principal(websocket, allow_cookie=True)
    principal.require_scope("read")  # a socket has no route declaration; its scope is here
    return ingest.live_snapshot(websocket.app.state.session_factory, principal, trial_id)


async def _pump(subscription: Subscription, websocket: WebSocket) -> None:
    while True:
        await websocket.send_json(await subscription.get())


async def _drain(websocket: WebSocket) -> None:
    """Read (and ignore) what the client sends, to notice when it goes away."""
    with contextlib.suppress(WebSocketDisconnect):
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return


@router.websocket("/trials/{trial_id}")
async def live_trial(websocket: WebSocket, trial_id: int) -> None:
    """First a ``hello`` snapshot, then the trial's live messages until the client leaves."""
    await websocket.accept()
    hub = live_hub(websocket.app)
    subscription = hub.subscribe(trial_id)
    try:
        try:
            hello = await run_in_threadpool(_hello, websocket, trial_id)
        except DomainError as exc:
            await refuse(websocket, exc)
            return
        await websocket.send_json(hello)
        tasks = {
            asyncio.create_task(_pump(subscription, websocket)),
            asyncio.create_task(_drain(websocket)),
        }
        done, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        for task in pending:
            task.cancel()
        for task in done:
            with contextlib.suppress(WebSocketDisconnect, RuntimeError, OSError):
                task.result()
    finally:
        hub.unsubscribe(subscription)
