"""What the bridge and live WebSockets share: authentication, revocation, bounded messages.

* Authentication (:func:`authenticate`): a bearer token in the ``Authorization`` header, or,
  for browsers, the session cookie from the same origin
  (:mod:`forceskill.services.accounts.socket_auth`).
* Revocation and access (:func:`run_guarded`): while a socket is open its credential is
  re-checked every 0.5 s; when the token is revoked, the session ends (logout, password
  change, expiry) or the account is deactivated, the socket gets an ``error`` message and is
  closed with code 4401 and the reason (``token revoked`` / ``session ended`` /
  ``account deactivated``). In the same read the socket's :data:`Access` re-decides, with the
  account as it stands now, whether the caller may still have what the socket serves (a role,
  a cohort's instructors, a subject's account or cohort, a trial's subject changed): if not,
  the socket is refused as HTTP would answer (4404 for a trial it may no longer see).
* Refusals (:func:`refuse`): an ``error`` message, then close code 4000 + the HTTP status of the
  error (4401, 4403, 4404, 4409, 4413, 4422); a crash is 1011. The HTTP error handlers never run
  for sockets: every failure is answered here.
* Messages out are strict JSON (:func:`send`, ``allow_nan=False``): a message that would hold a
  non-finite number is not sent (it is logged); messages in are bounded (:func:`receive_text`).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

import anyio
from fastapi import WebSocket
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from forceskill.api.deps import SESSION_COOKIE
from forceskill.services.accounts.access import Principal
from forceskill.services.accounts.socket_auth import (
    RECHECK_S,
    SocketCredential,
    authenticate_socket,
    current_principal,
)
from forceskill.services.errors import (
    DomainError,
    InvalidInput,
    PayloadTooLarge,
)
from forceskill.storage.engine import read_transaction, transaction

logger = logging.getLogger(__name__)

INTERNAL_ERROR = 1011

Access = Callable[[Session, Principal], None]
"""A socket's right to its data, re-decided at every re-check for the caller as they stand
now; raises the :class:`DomainError` the socket is refused with."""


class SocketClosed(Exception):
    """The client went away."""


def _authenticate(websocket: WebSocket, allow_cookie: bool) -> tuple[Principal, SocketCredential]:
    app = websocket.app
    with transaction(app.state.session_factory) as session:
        return authenticate_socket(
            session,
            app.state.secret_key,
            authorization=websocket.headers.get("authorization", ""),
            cookie=websocket.cookies.get(SESSION_COOKIE),
            origin=websocket.headers.get("origin"),
            host=websocket.headers.get("host"),
            allow_cookie=allow_cookie,
        )


async def authenticate(
    websocket: WebSocket, *, allow_cookie: bool
) -> tuple[Principal, SocketCredential]:
    """The socket's principal and credential (raises :class:`NotAuthenticated`)."""
    return await run_in_threadpool(_authenticate, websocket, allow_cookie)


async def open_socket(
    websocket: WebSocket, *, allow_cookie: bool, scope: str
) -> tuple[Principal, SocketCredential] | None:
    """Accept and authenticate a socket for ``scope``; None once it has been refused."""
    await websocket.accept()
    try:
        principal, credential = await authenticate(websocket, allow_cookie=allow_cookie)
        principal.require_scope(scope)  # a socket has no route declaration; its scope is here
        await run_in_threadpool(_note_use, websocket, credential)
    except DomainError as exc:
        await refuse(websocket, exc)
        return None
    except Exception:
        logger.exception("WebSocket authentication failed")
        await close(websocket, INTERNAL_ERROR, "internal error")
        return None
    return principal, credential


def _note_use(websocket: WebSocket, credential: SocketCredential) -> None:
    """Record a token's use while its socket is open: at most once a minute, in a transaction
    of its own (as for HTTP requests; a failure is logged, never the socket's error)."""
    recorder = websocket.app.state.token_use
    if credential.token_id is not None and recorder.due(credential.token_id):
        recorder.record(websocket.app.state.session_factory, credential.token_id)


def _refusal(
    websocket: WebSocket, credential: SocketCredential, access: Access
) -> DomainError | None:
    """Why the socket may no longer stay open (its credential ended, or its access), or None:
    one read transaction (on SQLite a deferred one: it never takes or waits for the write lock),
    so both see the rows as committed now by any server process."""
    try:
        with read_transaction(websocket.app.state.session_factory) as session:
            access(session, current_principal(session, credential))
    except DomainError as exc:
        return exc
    _note_use(websocket, credential)
    return None


async def _watch(websocket: WebSocket, credential: SocketCredential, access: Access) -> DomainError:
    """Return the refusal once the credential or the access has ended (checks every
    ``RECHECK_S``)."""
    while True:
        await asyncio.sleep(RECHECK_S)
        refusal = await run_in_threadpool(_refusal, websocket, credential, access)
        if refusal is not None:
            return refusal


@dataclass(frozen=True)
class Outcome:
    """How the first of :func:`first_to_finish`'s works ended: its position, result or error."""

    index: int
    result: Any = None
    error: Exception | None = None


async def first_to_finish(*works: Awaitable[Any]) -> Outcome:
    """Run ``works`` together; when the first ends (returning or raising), cancel the others.

    An anyio task group, not bare asyncio tasks: a cancellation from outside (the server or a
    test client tearing the socket down) reaches every child and ends in the scope that asked
    for it, instead of escaping the handler as a stray ``CancelledError``.
    """
    finished: list[Outcome] = []

    async def run(index: int, work: Awaitable[Any]) -> None:
        try:
            outcome = Outcome(index, result=await work)
        except Exception as exc:  # reported to the caller through the outcome
            outcome = Outcome(index, error=exc)
        if not finished:
            finished.append(outcome)
        group.cancel_scope.cancel()

    async with anyio.create_task_group() as group:
        for index, work in enumerate(works):
            group.start_soon(run, index, work)
    return finished[0]


async def run_guarded(
    websocket: WebSocket, credential: SocketCredential, work: Awaitable[None], *, access: Access
) -> None:
    """Run ``work`` until it ends, the credential does (then close with 4401 and why) or
    ``access`` refuses the caller as they stand now (then close as it answers, e.g. 4404).

    Errors of ``work`` are answered on the socket (see :func:`refuse`), never re-raised.
    """
    outcome = await first_to_finish(work, _watch(websocket, credential, access))
    if outcome.index == 1:
        if outcome.error is None:
            await refuse(websocket, outcome.result)
        else:
            logger.error("re-checking a socket failed", exc_info=outcome.error)
            await close(websocket, INTERNAL_ERROR, "internal error")
        return
    error = outcome.error
    if error is None or isinstance(error, SocketClosed):
        return
    if isinstance(error, DomainError):
        await refuse(websocket, error)
        return
    logger.error("WebSocket handler failed", exc_info=error)
    await close(websocket, INTERNAL_ERROR, "internal error")


async def refuse(websocket: WebSocket, error: DomainError, first_seq: int | None = None) -> None:
    """Tell the client why, then close with 4000 + the HTTP status of the error.

    A 401 closes with the error's message as the reason (``token revoked`` ...), so a client
    that only sees the close frame still learns it.
    """
    body = {"type": "error", "code": error.code, "message": error.message, "first_seq": first_seq}
    reason = error.message if error.status_code == 401 else error.code
    with contextlib.suppress(SocketClosed):
        await send(websocket, body)
    await close(websocket, 4000 + error.status_code, reason[:120])


async def close(websocket: WebSocket, code: int, reason: str) -> None:
    """Close the socket (nothing if it is closed already)."""
    with contextlib.suppress(RuntimeError, OSError):
        await websocket.close(code=code, reason=reason)


async def send(websocket: WebSocket, message: dict[str, Any]) -> bool:
    """Send strict JSON; a message with a non-finite number is dropped (and logged): False.

    Raises
    ------
    SocketClosed
        The client has gone.
    """
    try:
        text = json.dumps(message, allow_nan=False, separators=(",", ":"))
    except ValueError:
        logger.error("not sent: a %r message holds a non-finite number", message.get("type"))
        return False
    try:
        await websocket.send_text(text)
    except (RuntimeError, OSError) as exc:
        raise SocketClosed from exc
    return True


async def receive_message(websocket: WebSocket, max_bytes: int) -> str | bytes:
    """The next message as it came: text, or bytes (a binary frame); at most ``max_bytes``.

    Raises
    ------
    SocketClosed
        The client closed the socket.
    PayloadTooLarge
        A longer message.
    """
    try:
        message = await websocket.receive()
    except RuntimeError as exc:  # received after the disconnect
        raise SocketClosed from exc
    if message["type"] == "websocket.disconnect":
        raise SocketClosed
    raw: str | bytes = message.get("text") or message.get("bytes") or ""
    size = len(raw) if isinstance(raw, bytes) or raw.isascii() else len(raw.encode())
    if size > max_bytes:
        raise PayloadTooLarge(f"a message may hold at most {max_bytes} bytes")
    return raw


async def receive_text(websocket: WebSocket, max_bytes: int) -> str:
    """The next text (or UTF-8 bytes) message, at most ``max_bytes`` long.

    Raises
    ------
    SocketClosed
        The client closed the socket.
    PayloadTooLarge, InvalidInput
        A longer message, or bytes that are not UTF-8.
    """
    raw = await receive_message(websocket, max_bytes)
    if isinstance(raw, bytes):
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            raise InvalidInput("messages must be UTF-8 JSON text") from None
    return raw
