"""Who is on a WebSocket, and whether they still may be: authenticated once, re-checked often.

Bridges authenticate with ``Authorization: Bearer <token>``; browsers with the session cookie
from the same origin (the ``Origin`` header must name the ``Host``: a WebSocket carries no CSRF
header, so this stops another site's page from opening a socket with the user's cookie). A
token in the URL (``?token=``) is never accepted: URLs end up in access logs.

An open socket keeps its :class:`SocketCredential` and re-reads it from the database
(:func:`current_principal`) at least every :data:`RECHECK_S` seconds and before each stored
bridge batch: the credential's row and the account as they stand now, role included, so the
socket's handler re-decides access with the same rule as HTTP. The database is the one place
every server process sees, so a revocation or an access change in any process reaches sockets
in all of them. The reasons are the close reasons of code 4401.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Literal
from urllib.parse import urlsplit

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.services.accounts import users
from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.accounts.security import token_digest
from forceskill.services.errors import NotAuthenticated
from forceskill.storage.base import utcnow
from forceskill.storage.models import ApiToken, LoginSession, User

RECHECK_S = 0.5
"""Longest time between two checks of an open socket's credential."""

TOKEN_REVOKED = "token revoked"
SESSION_ENDED = "session ended"
ACCOUNT_DEACTIVATED = "account deactivated"


@dataclass(frozen=True)
class SocketCredential:
    """The credential a socket was opened with: its kind and keyed hash (never the secret),
    and a token's row id (its use is recorded as for HTTP requests)."""

    kind: Literal["token", "session"]
    digest: str
    user_id: int
    token_id: int | None = None


def authenticate_socket(
    session: Session,
    secret_key: str,
    *,
    authorization: str,
    cookie: str | None,
    origin: str | None,
    host: str | None,
    allow_cookie: bool,
) -> tuple[Principal, SocketCredential]:
    """The principal behind a bearer token or (if ``allow_cookie``) a same-origin cookie.

    Raises
    ------
    NotAuthenticated
        No credential, a malformed header, a revoked token, an ended session, or a cookie
        sent from another origin.
    """
    if authorization:
        scheme, _, value = authorization.partition(" ")
        token = value.strip()
        if scheme.lower() != "bearer" or not token:
            raise NotAuthenticated("use 'Authorization: Bearer <token>'")
        principal = users.resolve_token(session, secret_key, token)
        digest = token_digest(secret_key, token)
        credential = SocketCredential("token", digest, principal.user.id, principal.credential_id)
        return principal, credential
    if not allow_cookie or not cookie:
        raise NotAuthenticated("send an API token in the 'Authorization: Bearer' header")
    if origin is None or urlsplit(origin).netloc != host:
        raise NotAuthenticated("a cookie login needs a same-origin socket; use a token")
    principal, _ = users.resolve_session(session, secret_key, cookie)
    return principal, SocketCredential(
        "session", token_digest(secret_key, cookie), principal.user.id
    )


def _aware(moment: datetime) -> datetime:
    return moment if moment.tzinfo is not None else moment.replace(tzinfo=UTC)


def current_principal(session: Session, credential: SocketCredential) -> Principal:
    """The credential's principal as the database holds it now (its role and scopes as an HTTP
    request would get them), for re-deciding what the socket may still serve.

    Reads two rows by key (the user; the token or session by its unique hash): cheap enough
    twice a second per socket. A deactivated account is named as such even when its sessions
    were deleted with it.

    Raises
    ------
    NotAuthenticated
        The credential has ended; the message is the close reason (``token revoked``,
        ``session ended``, ``account deactivated``).
    """
    user = session.get(User, credential.user_id)
    if user is None or not user.is_active:
        raise NotAuthenticated(ACCOUNT_DEACTIVATED)
    if credential.kind == "token":
        row = session.scalar(select(ApiToken).where(ApiToken.token_hash == credential.digest))
        if row is None or row.revoked_at is not None:
            raise NotAuthenticated(TOKEN_REVOKED)
        return Principal(user=user, scopes=frozenset(row.scopes), via="token", credential_id=row.id)
    login = session.scalar(select(LoginSession).where(LoginSession.token_hash == credential.digest))
    if login is None or _aware(login.expires_at) < utcnow():
        raise NotAuthenticated(SESSION_ENDED)
    return Principal(
        user=user, scopes=ROLE_SCOPES[user.role], via="session", credential_id=login.id
    )
