"""Legal holds: a subject under one keeps everything; retention skips them and erasure is
refused (409, nothing changed) until an admin clears the hold."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import Select, select
from sqlalchemy.orm import Session

from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal, missing
from forceskill.services.errors import Conflict
from forceskill.storage.base import utcnow
from forceskill.storage.models import Subject, Trial, UserRole
from forceskill.storage.models_governance import LegalHold


class SubjectOnHold(Conflict):
    """The subject is under a legal hold: nothing of theirs may be deleted."""

    code = "legal_hold"


@dataclass(frozen=True)
class Hold:
    """A subject's hold; ``held`` False (the rest None): none."""

    subject_id: int
    held: bool
    reason: str | None = None
    set_by_id: int | None = None
    set_at: datetime | None = None


def held_subjects() -> Select[tuple[int]]:
    """The ids of the subjects under a hold (a subquery for retention's deletions)."""
    return select(LegalHold.subject_id)


def held_trials() -> Select[tuple[int]]:
    """The ids of the trials of subjects under a hold."""
    return select(Trial.id).where(Trial.subject_id.in_(held_subjects()))


def hold_of(session: Session, subject_id: int) -> Hold:
    row = session.get(LegalHold, subject_id)
    if row is None:
        return Hold(subject_id, False)
    return Hold(subject_id, True, row.reason, row.set_by_id, row.set_at)


def ensure_not_held(session: Session, subject_id: int) -> None:
    """Refuse (409 ``legal_hold``) anything that would delete a held subject's data."""
    if session.get(LegalHold, subject_id) is not None:
        raise SubjectOnHold(
            f"subject {subject_id} is under a legal hold; an admin must clear it first"
        )


def _subject(session: Session, principal: Principal, subject_id: int) -> Subject:
    principal.require_role(UserRole.ADMIN)
    subject = session.get(Subject, subject_id)
    if subject is None:
        raise missing("subject", subject_id)
    return subject


def list_holds(session: Session, principal: Principal) -> list[Hold]:
    """Every hold, by subject id (admins)."""
    principal.require_role(UserRole.ADMIN)
    ids = session.scalars(select(LegalHold.subject_id).order_by(LegalHold.subject_id))
    return [hold_of(session, subject_id) for subject_id in ids]


def set_hold(session: Session, principal: Principal, subject_id: int, *, reason: str) -> Hold:
    """Put a subject under a hold, or change its reason (admins); audited."""
    subject = _subject(session, principal, subject_id)
    row = session.get(LegalHold, subject.id) or LegalHold(subject_id=subject.id)
    row.reason, row.set_by_id, row.set_at = reason, principal.user.id, utcnow()
    session.add(row)
    session.flush()
    audit.record(session, principal.user, "set_legal_hold", "subject", subject.id, reason=reason)
    return hold_of(session, subject.id)


def clear_hold(session: Session, principal: Principal, subject_id: int) -> Hold:
    """Lift a subject's hold (admins; none to lift is fine); audited when there was one."""
    subject = _subject(session, principal, subject_id)
    row = session.get(LegalHold, subject.id)
    if row is not None:
        session.delete(row)
        session.flush()
        audit.record(session, principal.user, "clear_legal_hold", "subject", subject.id)
    return hold_of(session, subject.id)
