"""Data governance (admins): the site's retention policy, legal holds, erasing a subject."""

from __future__ import annotations

from dataclasses import asdict

from fastapi import APIRouter, Request

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.schemas.governance import (
    ErasedRead,
    EraseRequest,
    HoldRead,
    HoldSet,
    RetentionRead,
    RetentionSet,
)
from forceskill.services.governance import erasure, holds, policy

router = APIRouter(tags=["governance"])


@router.get("/retention", response_model=RetentionRead, dependencies=[require_scope("admin")])
def read_retention(
    request: Request, principal: CurrentPrincipal, session: DbSession
) -> RetentionRead:
    """The retention policy the sweep applies."""
    settings = request.app.state.settings
    return RetentionRead(**asdict(policy.read_policy(session, principal, settings)))


@router.put("/retention", response_model=RetentionRead, dependencies=[require_scope("admin")])
def set_retention(
    body: RetentionSet, request: Request, principal: CurrentPrincipal, session: DbSession
) -> RetentionRead:
    """Store the whole policy; the next sweep (hourly, or `POST /media/sweep`) applies it."""
    settings = request.app.state.settings
    stored = policy.set_policy(session, principal, settings, **body.model_dump())
    return RetentionRead(**asdict(stored))


@router.get("/legal-holds", response_model=list[HoldRead], dependencies=[require_scope("admin")])
def list_holds(principal: CurrentPrincipal, session: DbSession) -> list[HoldRead]:
    """Every subject under a legal hold, with its reason, who set it and when."""
    return [HoldRead(**asdict(hold)) for hold in holds.list_holds(session, principal)]


@router.put(
    "/subjects/{subject_id}/legal-hold",
    response_model=HoldRead,
    dependencies=[require_scope("admin")],
)
def set_hold(
    subject_id: int, body: HoldSet, principal: CurrentPrincipal, session: DbSession
) -> HoldRead:
    """Put the subject under a legal hold: retention skips them, erasure is refused."""
    return HoldRead(**asdict(holds.set_hold(session, principal, subject_id, reason=body.reason)))


@router.delete(
    "/subjects/{subject_id}/legal-hold",
    response_model=HoldRead,
    dependencies=[require_scope("admin")],
)
def clear_hold(subject_id: int, principal: CurrentPrincipal, session: DbSession) -> HoldRead:
    return HoldRead(**asdict(holds.clear_hold(session, principal, subject_id)))


@router.post(
    "/subjects/{subject_id}/erase",
    response_model=ErasedRead,
    dependencies=[require_scope("admin")],
)
def erase_subject(
    subject_id: int,
    body: EraseRequest,
    request: Request,
    principal: CurrentPrincipal,
    session: DbSession,
) -> ErasedRead:
    """Erase the subject everywhere (409 under a legal hold); ``confirm_code`` repeats their
    code."""
    store = request.app.state.media_store
    erased = erasure.erase_subject(session, principal, store, subject_id, confirm=body.confirm_code)
    return ErasedRead(**asdict(erased))
