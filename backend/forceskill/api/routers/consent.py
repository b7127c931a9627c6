"""Consent: a subject's consent to video and to research use, with who recorded it and when."""

from __future__ import annotations

from dataclasses import asdict

from fastapi import APIRouter, Request

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.schemas.media import ConsentRead, ConsentSet
from forceskill.services.consent import consent

router = APIRouter(prefix="/subjects", tags=["consent"])


@router.get(
    "/{subject_id}/consent", response_model=ConsentRead, dependencies=[require_scope("read")]
)
def read_consent(subject_id: int, principal: CurrentPrincipal, session: DbSession) -> ConsentRead:
    """The subject's consent (both false, ``recorded_at`` null, when never recorded)."""
    return ConsentRead(**asdict(consent.read_consent(session, principal, subject_id)))


@router.put(
    "/{subject_id}/consent", response_model=ConsentRead, dependencies=[require_scope("write")]
)
def set_consent(
    subject_id: int,
    body: ConsentSet,
    request: Request,
    principal: CurrentPrincipal,
    session: DbSession,
) -> ConsentRead:
    """Record the consent; withdrawing video consent deletes every video of the subject."""
    store = request.app.state.media_store
    result = consent.set_consent(
        session, principal, store, subject_id, video=body.video, research=body.research
    )
    return ConsentRead(**asdict(result))
