"""Request dependencies: one transaction per request (a read for GET/HEAD/OPTIONS), the
authenticated principal, CSRF, and the scope every route declares (`require_scope`, `public`)."""

from __future__ import annotations

import hmac
from collections.abc import AsyncIterator, Callable, Iterator
from typing import Annotated, Any

import anyio
from anyio import CapacityLimiter
from fastapi import BackgroundTasks, Depends, Request
from fastapi.routing import APIRoute
from sqlalchemy import Engine
from sqlalchemy.orm import Session

from forceskill.services.accounts import users
from forceskill.services.accounts.access import SCOPES, Principal
from forceskill.services.errors import Forbidden, NotAuthenticated
from forceskill.settings import Settings
from forceskill.storage import write_gate
from forceskill.storage.engine import read_transaction, transaction

SESSION_COOKIE = "forceskill_session"
CSRF_HEADER = "X-CSRF-Token"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


SiteSettings = Annotated[Settings, Depends(get_settings)]
"""The site's settings (a route reading a site choice, such as its proficiency standard)."""


async def take_turn(request: Request) -> AsyncIterator[write_gate.Turn | None]:
    """A writing request's turn among this process's SQLite writers, waited for in a thread of
    its own (never one of the request threadpool, which the holder needs to finish)."""
    bind = request.app.state.session_factory.kw.get("bind")
    if request.method in SAFE_METHODS or not isinstance(bind, Engine) or bind.name != "sqlite":
        yield None  # reads, PostgreSQL, and sessions joined to a test's connection
        return
    database = str(bind.url.database)
    turn = await anyio.to_thread.run_sync(write_gate.Turn, database, limiter=CapacityLimiter(1))
    try:
        yield turn
    finally:
        turn.give_back()


def get_session(
    request: Request,
    turn: Annotated[write_gate.Turn | None, Depends(take_turn, scope="function")],
) -> Iterator[Session]:
    """The request's unit of work: committed if the route returns, rolled back if it raises.

    GET, HEAD and OPTIONS get a read transaction instead: it never waits for a writer on SQLite
    and refuses to write, so reading can neither block nor fail another request.
    """
    factory = request.app.state.session_factory
    if request.method in SAFE_METHODS:
        with read_transaction(factory) as session:
            yield session
        return
    options = {write_gate.TURN: turn} if turn is not None else {}
    with transaction(factory, execution_options=options) as session:
        yield session


# scope="function": commit before the response is sent, so an acknowledged write is durable.
DbSession = Annotated[Session, Depends(get_session, scope="function")]


async def _record_use(request: Request, token_id: int) -> None:
    """Write a token's use in a thread of its own (it may wait for SQLite's writers)."""
    recorder, factory = request.app.state.token_use, request.app.state.session_factory
    await anyio.to_thread.run_sync(recorder.record, factory, token_id, limiter=CapacityLimiter(1))


def get_principal(request: Request, session: DbSession, later: BackgroundTasks) -> Principal:
    """Bearer token first, else the session cookie (whose unsafe requests must carry CSRF).

    A token's use is written after the response, in its own transaction, at most once a minute.
    """
    secret = request.app.state.secret_key
    authorization = request.headers.get("Authorization", "")
    if authorization:
        scheme, _, token = authorization.partition(" ")
        if scheme.lower() != "bearer" or not token:
            raise NotAuthenticated("use 'Authorization: Bearer <token>'")
        principal = users.resolve_token(session, secret, token.strip())
        recorder = request.app.state.token_use
        if principal.credential_id is not None and recorder.due(principal.credential_id):
            later.add_task(_record_use, request, principal.credential_id)
        return principal
    cookie = request.cookies.get(SESSION_COOKIE)
    if not cookie:
        raise NotAuthenticated("log in or send an API token")
    principal, csrf = users.resolve_session(session, secret, cookie)
    if request.method not in SAFE_METHODS:
        sent = request.headers.get(CSRF_HEADER, "")
        if not hmac.compare_digest(sent.encode(), csrf.encode()):
            raise Forbidden(f"missing or wrong {CSRF_HEADER} header")
    return principal


CurrentPrincipal = Annotated[Principal, Depends(get_principal)]


def read_principal(request: Request, later: BackgroundTasks) -> Principal:
    """The caller, resolved in a short read transaction of its own, for routes that must not
    hold a write transaction: ingest, which opens its own."""
    with read_transaction(request.app.state.session_factory) as session:
        return get_principal(request, session, later)


ReadPrincipal = Annotated[Principal, Depends(read_principal)]


PUBLIC = "public"
"""Declared by routes anyone may call (login, health)."""
ANY_SCOPE = "authenticated"
"""Declared by routes any valid credential may call, whatever its scopes (who am I)."""

_DECLARED: dict[Callable[..., Any], str] = {}


def require_scope(scope: str | None, resolver: Callable[..., Principal] = get_principal) -> Any:
    """A route dependency refusing (403) a credential without `scope`; None means any scope.

    Put it in the route decorator's ``dependencies=``: it is the route's declared scope, read
    back by `declared_scope` (for the OpenAPI ``x-required-scope`` and the scope tests).
    `resolver` is how the route authenticates (ingest routes resolve in their own transaction);
    FastAPI resolves it once per request, shared with the route's own principal parameter.
    """
    if scope is not None and scope not in SCOPES:
        raise ValueError(f"unknown scope {scope!r}")

    authenticated = Depends(resolver)

    def check(principal: Principal = authenticated) -> None:
        if scope is not None:
            principal.require_scope(scope)

    _DECLARED[check] = scope or ANY_SCOPE
    return Depends(check)


def _anyone() -> None:
    """Marks a route as open to anonymous callers."""


_DECLARED[_anyone] = PUBLIC


def public() -> Any:
    """The declaration of a route open to anonymous callers."""
    return Depends(_anyone)


def declared_scope(route: APIRoute) -> str | None:
    """The scope `route` declares in its ``dependencies=`` (or PUBLIC / ANY_SCOPE), else None."""
    for dependency in route.dependencies:
        if dependency.dependency in _DECLARED:
            return _DECLARED[dependency.dependency]
    return None
