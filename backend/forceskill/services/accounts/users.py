"""Users, password login with rate limiting, browser sessions and scoped API tokens."""

from __future__ import annotations

import secrets
from dataclasses import dataclass
from datetime import datetime, timedelta

from sqlalchemy import delete, func, select, update
from sqlalchemy.orm import Session

from forceskill.services.accounts import audit
from forceskill.services.accounts.access import ROLE_SCOPES, SCOPES, Principal
from forceskill.services.accounts.security import (
    hash_password,
    new_token,
    password_problem,
    token_digest,
    verify_against_dummy,
    verify_password,
)
from forceskill.services.errors import (
    Conflict,
    Forbidden,
    InvalidInput,
    NotAuthenticated,
    NotFound,
)
from forceskill.storage.base import utcnow
from forceskill.storage.models import ApiToken, LoginSession, User, UserRole


def create_user(
    session: Session,
    actor: User | None,
    *,
    email: str,
    display_name: str,
    role: UserRole,
    password: str,
) -> User:
    email = email.strip().lower()
    if problem := password_problem(password, email, email.split("@")[0], display_name):
        raise InvalidInput(problem)
    if session.scalar(select(User.id).where(User.email == email)) is not None:
        raise Conflict(f"a user with email {email} already exists")
    user = User(
        email=email, display_name=display_name, role=role, password_hash=hash_password(password)
    )
    session.add(user)
    session.flush()
    audit.record(session, actor, "create", "user", user.id, email=email, role=role.value)
    return user


def update_user(
    session: Session,
    actor: User,
    user_id: int,
    *,
    display_name: str | None = None,
    role: UserRole | None = None,
    is_active: bool | None = None,
    password: str | None = None,
    keep: Principal | None = None,
) -> User:
    """Change a user; a new password ends their other sessions and revokes their tokens.

    `keep` is the credential making the change: if it is the user's own, it stays valid.
    """
    user = get_user(session, user_id)
    ended: dict[str, int] = {}
    if password is not None:
        context = (user.email, user.email.split("@")[0], user.display_name)
        if problem := password_problem(password, *context):
            raise InvalidInput(problem)
        user.password_hash = hash_password(password)
        ended = end_credentials(session, user, keep=keep)
    if display_name is not None:
        user.display_name = display_name
    if _would_leave_no_admin(session, user, role, is_active):
        raise Conflict("this is the last active admin account; make another admin first")
    if role is not None:
        user.role = role
    if is_active is not None:
        user.is_active = is_active
        if not is_active:
            session.execute(delete(LoginSession).where(LoginSession.user_id == user.id))
    session.flush()
    audit.record(session, actor, "update", "user", user.id, password=password is not None, **ended)
    return user


def change_own_password(session: Session, principal: Principal, *, current: str, new: str) -> None:
    """A signed-in user's own change: the current password is checked; this session stays."""
    if principal.via != "session":
        raise Forbidden("change your password from a signed-in browser session, not a token")
    if not verify_password(principal.user.password_hash, current):
        raise Forbidden("the current password is wrong")
    update_user(session, principal.user, principal.user.id, password=new, keep=principal)


def end_credentials(session: Session, user: User, *, keep: Principal | None) -> dict[str, int]:
    """End every session and revoke every token of `user`, except `keep` if it is theirs.

    Tokens are revoked, not kept: whoever learnt the old password may have minted one.
    """
    own = keep if keep is not None and keep.user.id == user.id else None
    sessions = delete(LoginSession).where(LoginSession.user_id == user.id)
    tokens = (
        update(ApiToken)
        .where(ApiToken.user_id == user.id, ApiToken.revoked_at.is_(None))
        .values(revoked_at=utcnow())
    )
    if own is not None and own.via == "session":
        sessions = sessions.where(LoginSession.id != own.credential_id)
    if own is not None and own.via == "token":
        tokens = tokens.where(ApiToken.id != own.credential_id)
    ended = session.execute(sessions).rowcount  # type: ignore[attr-defined]
    revoked = session.execute(tokens).rowcount  # type: ignore[attr-defined]
    return {"sessions_ended": ended, "tokens_revoked": revoked}


def _would_leave_no_admin(
    session: Session, user: User, role: UserRole | None, is_active: bool | None
) -> bool:
    """Whether demoting or deactivating `user` removes the last active admin."""
    if user.role is not UserRole.ADMIN or not user.is_active:
        return False
    if (role is None or role is UserRole.ADMIN) and is_active is not False:
        return False
    others = select(func.count()).where(
        User.role == UserRole.ADMIN, User.is_active.is_(True), User.id != user.id
    )
    return not session.scalar(others)


def get_user(session: Session, user_id: int) -> User:
    user = session.get(User, user_id)
    if user is None:
        raise NotFound(f"no user with id {user_id}")
    return user


def list_users(session: Session) -> list[User]:
    return list(session.scalars(select(User).order_by(User.id)))


@dataclass(frozen=True)
class NewSession:
    """A login's cookie token (shown once) and the CSRF token the page must echo."""

    token: str
    csrf_token: str
    user: User
    expires_at: datetime


def login(
    session: Session,
    secret_key: str,
    *,
    email: str,
    password: str,
    session_hours: float,
) -> NewSession:
    """Check a password and open a browser session (rate limiting is the caller's edge)."""
    email = email.strip().lower()
    user = session.scalar(select(User).where(User.email == email))
    if user is None or not user.is_active:
        verify_against_dummy(password)
        raise NotAuthenticated("wrong email or password")
    if not verify_password(user.password_hash, password):
        raise NotAuthenticated("wrong email or password")
    token = new_token()
    csrf = secrets.token_urlsafe(24)
    expires = utcnow() + timedelta(hours=session_hours)
    session.add(
        LoginSession(
            user_id=user.id,
            token_hash=token_digest(secret_key, token),
            csrf_token=csrf,
            expires_at=expires,
        )
    )
    session.flush()
    audit.record(session, user, "login", "user", user.id)
    return NewSession(token=token, csrf_token=csrf, user=user, expires_at=expires)


def logout(session: Session, secret_key: str, token: str) -> None:
    session.execute(
        delete(LoginSession).where(LoginSession.token_hash == token_digest(secret_key, token))
    )


def resolve_session(session: Session, secret_key: str, token: str) -> tuple[Principal, str]:
    """The principal and CSRF token behind a session cookie, or NotAuthenticated."""
    row = session.scalar(
        select(LoginSession).where(LoginSession.token_hash == token_digest(secret_key, token))
    )
    if row is None or row.expires_at < utcnow() or not row.user.is_active:
        raise NotAuthenticated("your session has ended; log in again")
    scopes = ROLE_SCOPES[row.user.role]
    principal = Principal(user=row.user, scopes=scopes, via="session", credential_id=row.id)
    return principal, row.csrf_token


@dataclass(frozen=True)
class NewToken:
    """A freshly created API token; `token` is shown this once and never again."""

    token: str
    row: ApiToken


def create_token(
    session: Session, secret_key: str, principal: Principal, *, name: str, scopes: list[str]
) -> NewToken:
    """A token for the caller, with no scope beyond their role and the credential in use."""
    owner = principal.user
    unknown = sorted(set(scopes) - set(SCOPES))
    if unknown:
        raise InvalidInput(f"unknown scopes {unknown}; choose from {list(SCOPES)}")
    if not scopes:
        raise InvalidInput("a token needs at least one scope")
    beyond = sorted(set(scopes) - (ROLE_SCOPES[owner.role] & principal.scopes))
    if beyond:
        raise Forbidden(f"this account or credential cannot grant the scopes {beyond}")
    token = new_token()
    row = ApiToken(
        user_id=owner.id,
        name=name,
        prefix=token[:10],
        token_hash=token_digest(secret_key, token),
        scopes=sorted(set(scopes)),
    )
    session.add(row)
    session.flush()
    audit.record(session, owner, "create", "api_token", row.id, scopes=row.scopes)
    return NewToken(token=token, row=row)


def administers(principal: Principal) -> bool:
    """An admin account using a credential with the ``admin`` scope (not just any admin token)."""
    return principal.role is UserRole.ADMIN and "admin" in principal.scopes


def list_tokens(session: Session, principal: Principal) -> list[ApiToken]:
    """The caller's tokens; everyone's for an administering credential."""
    stmt = select(ApiToken).order_by(ApiToken.id)
    if not administers(principal):
        stmt = stmt.where(ApiToken.user_id == principal.user.id)
    return list(session.scalars(stmt))


def revoke_token(session: Session, principal: Principal, token_id: int) -> ApiToken:
    """Revoke at once: the next request with this token is refused."""
    row = session.get(ApiToken, token_id)
    if row is None or (not administers(principal) and row.user_id != principal.user.id):
        raise NotFound(f"no token with id {token_id}")
    if row.revoked_at is None:
        row.revoked_at = utcnow()
        session.flush()
        audit.record(session, principal.user, "revoke", "api_token", row.id)
    return row


def resolve_token(session: Session, secret_key: str, token: str) -> Principal:
    """The principal behind an API token, or NotAuthenticated; only reads (its use is recorded
    apart, by `token_use.TokenUseRecorder`)."""
    row = session.scalar(
        select(ApiToken).where(ApiToken.token_hash == token_digest(secret_key, token))
    )
    if row is None or row.revoked_at is not None or not row.user.is_active:
        raise NotAuthenticated("this API token is unknown or revoked")
    return Principal(user=row.user, scopes=frozenset(row.scopes), via="token", credential_id=row.id)
