"""Request dependencies: one transaction per request, the authenticated principal, CSRF."""

from __future__ import annotations

import hmac
from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Request
from sqlalchemy.orm import Session

from forceskill.services import accounts
from forceskill.services.access import Principal
from forceskill.services.errors import Forbidden, NotAuthenticated
from forceskill.settings import Settings
from forceskill.storage.engine import transaction

SESSION_COOKIE = "forceskill_session"
CSRF_HEADER = "X-CSRF-Token"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_session(request: Request) -> Iterator[Session]:
    """The request's unit of work: committed if the route returns, rolled back if it raises."""
    with transaction(request.app.state.session_factory) as session:
        yield session


# scope="function": commit before the response is sent, so an acknowledged write is durable.
DbSession = Annotated[Session, Depends(get_session, scope="function")]


def get_principal(request: Request, session: DbSession) -> Principal:
    """Bearer token first, else the session cookie (whose unsafe requests must carry CSRF)."""
    secret = request.app.state.secret_key
    authorization = request.headers.get("Authorization", "")
    if authorization:
        scheme, _, token = authorization.partition(" ")
        if scheme.lower() != "bearer" or not token:
            raise NotAuthenticated("use 'Authorization: Bearer <token>'")
        return accounts.resolve_token(session, secret, token.strip())
    cookie = request.cookies.get(SESSION_COOKIE)
    if not cookie:
        raise NotAuthenticated("log in or send an API token")
    principal, csrf = accounts.resolve_session(session, secret, cookie)
    if request.method not in SAFE_METHODS:
        sent = request.headers.get(CSRF_HEADER, "")
        if not hmac.compare_digest(sent.encode(), csrf.encode()):
            raise Forbidden(f"missing or wrong {CSRF_HEADER} header")
    return principal


CurrentPrincipal = Annotated[Principal, Depends(get_principal)]
