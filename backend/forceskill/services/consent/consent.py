"""Each subject's consent to video and, separately, to research use, with who recorded it when.

Consent is data checked where data is written and read: uploads of video for a subject without
video consent are refused (`require_video_consent`), and withdrawing it deletes every stored
video of the subject at once (`services.media.videos.delete_subject_videos`), audited. Other
domains read `consent_of`, or `research_consented` to select many subjects at once (the
research export).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import ColumnElement, select
from sqlalchemy.orm import Session

from forceskill.services.accounts import audit
from forceskill.services.accounts.access import (
    Principal,
    ensure_can_read_subject,
    ensure_can_write_subject,
    missing,
)
from forceskill.services.errors import Forbidden
from forceskill.services.media import videos
from forceskill.services.media.store import MediaStore
from forceskill.storage.base import utcnow
from forceskill.storage.models import Subject, User
from forceskill.storage.models_media import SubjectConsent


class NoVideoConsent(Forbidden):
    """Video of a subject who has not consented to video (or withdrew it)."""

    code = "no_video_consent"


@dataclass(frozen=True)
class Consent:
    """A subject's consent; ``recorded_at`` None: never recorded (neither given)."""

    subject_id: int
    video: bool
    research: bool
    recorded_by_id: int | None
    recorded_by_email: str | None
    recorded_at: datetime | None


def consent_of(session: Session, subject_id: int) -> Consent:
    """The subject's consent as stored (both false when never recorded); no access check."""
    row = session.get(SubjectConsent, subject_id)
    if row is None:
        return Consent(subject_id, False, False, None, None, None)
    email = None
    if row.recorded_by_id is not None:
        user = session.get(User, row.recorded_by_id)
        email = user.email if user is not None else None
    return Consent(subject_id, row.video, row.research, row.recorded_by_id, email, row.recorded_at)


def research_consented() -> ColumnElement[bool]:
    """SQL condition on `Subject`: research consent recorded and not withdrawn."""
    given = select(SubjectConsent.subject_id).where(SubjectConsent.research.is_(True))
    return Subject.id.in_(given)


def require_video_consent(session: Session, subject_id: int) -> None:
    """Refuse (403 ``no_video_consent``) video for a subject without video consent."""
    if not consent_of(session, subject_id).video:
        raise NoVideoConsent(
            "this subject has not consented to video; record their consent first "
            f"(PUT /api/v1/subjects/{subject_id}/consent)"
        )


def _subject(session: Session, principal: Principal, subject_id: int) -> Subject:
    subject = session.get(Subject, subject_id)
    if subject is None:
        raise missing("subject", subject_id)
    ensure_can_read_subject(session, principal, subject)
    return subject


def read_consent(session: Session, principal: Principal, subject_id: int) -> Consent:
    """The consent of a subject the caller may see (404 otherwise)."""
    _subject(session, principal, subject_id)
    return consent_of(session, subject_id)


def set_consent(
    session: Session,
    principal: Principal,
    store: MediaStore,
    subject_id: int,
    *,
    video: bool,
    research: bool,
) -> Consent:
    """Record a subject's consent (their trainee, their instructors, admins); audited.

    Withdrawing video consent deletes every video of the subject, its uploads in progress
    included: the rows now, the bytes as the transaction commits (audited with the count).
    """
    subject = _subject(session, principal, subject_id)
    ensure_can_write_subject(session, principal, subject)
    row = session.get(SubjectConsent, subject_id)
    before = consent_of(session, subject_id)
    if row is None:
        row = SubjectConsent(subject_id=subject_id, video=video, research=research)
        session.add(row)
    row.video, row.research = video, research
    row.recorded_by_id, row.recorded_at = principal.user.id, utcnow()
    session.flush()
    audit.record(
        session,
        principal.user,
        "set_consent",
        "subject",
        subject_id,
        video=video,
        research=research,
        video_before=before.video,
        research_before=before.research,
    )
    if not video:
        videos.delete_subject_videos(
            session, principal.user, store, subject_id, reason="video_consent_withdrawn"
        )
    return consent_of(session, subject_id)
