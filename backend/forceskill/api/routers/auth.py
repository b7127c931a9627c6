"""Password login to an HttpOnly, SameSite session cookie; logout; who am I."""

from __future__ import annotations

import math

from fastapi import APIRouter, Request, Response
from pydantic import BaseModel

from forceskill.api.deps import SESSION_COOKIE, CurrentPrincipal, DbSession, public, require_scope
from forceskill.api.error_responses import declare
from forceskill.api.schemas.accounts import LoginRequest, MeRead, PasswordChange, UserRead
from forceskill.services.accounts import users
from forceskill.services.errors import TooManyRequests

router = APIRouter(prefix="/auth", tags=["auth"])


def _me(principal_user, csrf: str | None) -> MeRead:  # type: ignore[no-untyped-def]
    base = UserRead.model_validate(principal_user).model_dump()
    subject = principal_user.subject
    return MeRead(**base, subject_id=subject.id if subject else None, csrf_token=csrf)


@router.post(
    "/login", response_model=MeRead, dependencies=[public()], responses=declare(401, 429, 503)
)
def login(body: LoginRequest, request: Request, response: Response, session: DbSession) -> MeRead:
    """Open a browser session. Failed attempts back off exponentially per account + address."""
    settings = request.app.state.settings
    limiter = request.app.state.login_limiter
    # request.client is the peer, or what a trusted proxy forwarded (FORCESKILL_TRUSTED_PROXIES)
    client = request.client.host if request.client else "unknown"
    key = f"{body.email.strip().lower()}|{client}"
    wait = limiter.wait_s(key)
    if wait > 0:
        raise TooManyRequests(
            f"too many failed logins; try again in {math.ceil(wait)} s",
            {"retry_after_s": math.ceil(wait)},
        )
    try:
        opened = users.login(
            session,
            request.app.state.secret_key,
            email=body.email,
            password=body.password,
            session_hours=settings.session_hours,
        )
    except users.NotAuthenticated:
        limiter.fail(key)
        raise
    limiter.succeed(key)
    response.set_cookie(
        SESSION_COOKIE,
        opened.token,
        httponly=True,
        samesite="strict",
        secure=settings.cookie_secure,
        max_age=int(settings.session_hours * 3600),
        path="/",
    )
    return _me(opened.user, opened.csrf_token)


@router.post("/logout", status_code=204, dependencies=[public()])
def logout(request: Request, response: Response, session: DbSession) -> None:
    cookie = request.cookies.get(SESSION_COOKIE)
    if cookie:
        users.logout(session, request.app.state.secret_key, cookie)
    response.delete_cookie(SESSION_COOKIE, path="/")


class SessionStatus(BaseModel):
    authenticated: bool
    user: MeRead | None = None


@router.get("/status", response_model=SessionStatus, dependencies=[public()])
def status(request: Request, session: DbSession) -> SessionStatus:
    """Whether the browser's cookie is a live session (200 either way, for page start-up)."""
    cookie = request.cookies.get(SESSION_COOKIE)
    if not cookie:
        return SessionStatus(authenticated=False)
    try:
        principal, csrf = users.resolve_session(session, request.app.state.secret_key, cookie)
    except users.NotAuthenticated:
        return SessionStatus(authenticated=False)
    return SessionStatus(authenticated=True, user=_me(principal.user, csrf))


@router.get("/me", response_model=MeRead, dependencies=[require_scope(None)])
def me(request: Request, principal: CurrentPrincipal, session: DbSession) -> MeRead:
    """The caller, with the CSRF token the page must send on state-changing requests."""
    csrf = None
    cookie = request.cookies.get(SESSION_COOKIE)
    if principal.via == "session" and cookie:
        _, csrf = users.resolve_session(session, request.app.state.secret_key, cookie)
    return _me(principal.user, csrf)


@router.post("/password", status_code=204, dependencies=[require_scope("write")])
def change_password(body: PasswordChange, principal: CurrentPrincipal, session: DbSession) -> None:
    """Change your own password (browser session only); your other sessions and tokens end."""
    users.change_own_password(
        session, principal, current=body.current_password, new=body.new_password
    )
