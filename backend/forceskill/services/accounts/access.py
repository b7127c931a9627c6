"""Who is asking, and what they may see: the one place that decides visibility of subjects.

Scopes are checked where a request enters (each route declares its scope, `api.deps`); the
helpers here decide visibility and role only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from sqlalchemy import ColumnElement, false, select, true
from sqlalchemy.orm import Session

from forceskill.services.errors import Forbidden, NotFound
from forceskill.storage.models import CohortInstructor, Subject, User, UserRole

SCOPES = ("read", "write", "ingest", "robot", "admin", "rate", "research")
ROLE_SCOPES: dict[UserRole, frozenset[str]] = {
    UserRole.ADMIN: frozenset(SCOPES),
    # `research`: the de-identified export of consented subjects (services/exports/research),
    # of the subjects the account may already read in full (an instructor: their cohorts').
    UserRole.INSTRUCTOR: frozenset({"read", "write", "ingest", "robot", "rate", "research"}),
    UserRole.TRAINEE: frozenset({"read", "write", "ingest"}),
    # A rater holds only `rate`, which only the campaign rater routes declare: their queues.
    UserRole.RATER: frozenset({"rate"}),
}


class InsufficientScope(Forbidden):
    """The credential is valid but was not granted the scope this operation declares."""

    message_start = "this credential lacks the"


@dataclass(frozen=True)
class Principal:
    """An authenticated caller: the user and the scopes of the credential used."""

    user: User
    scopes: frozenset[str]
    via: Literal["session", "token"]
    credential_id: int | None = None
    """The `LoginSession` or `ApiToken` row id (None for in-process principals)."""

    @property
    def role(self) -> UserRole:
        return self.user.role

    def require_scope(self, scope: str) -> None:
        if scope not in self.scopes:
            raise InsufficientScope(f"{InsufficientScope.message_start} '{scope}' scope")

    def require_role(self, *roles: UserRole) -> None:
        if self.user.role not in roles:
            allowed = ", ".join(r.value for r in roles)
            raise Forbidden(f"only {allowed} accounts may do this")


def subject_visibility(principal: Principal) -> ColumnElement[bool]:
    """SQL condition on `Subject` selecting exactly the subjects this caller may read."""
    user = principal.user
    if user.role is UserRole.ADMIN:
        return true()
    if user.role is UserRole.INSTRUCTOR:
        cohorts = select(CohortInstructor.cohort_id).where(CohortInstructor.user_id == user.id)
        return Subject.cohort_id.in_(cohorts)
    if user.role is UserRole.RATER:
        return false()  # a rater sees trials only as their campaigns' blinded items
    return Subject.user_id == user.id


def can_read_subject(session: Session, principal: Principal, subject: Subject) -> bool:
    stmt = select(Subject.id).where(Subject.id == subject.id, subject_visibility(principal))
    return session.scalar(stmt) is not None


def missing(kind: str, ident: object) -> NotFound:
    """The one answer for a row that does not exist *or* that the caller may not see.

    Both read the same (404, no names), so a refusal reveals neither existence nor names.
    """
    return NotFound(f"no {kind} with id {ident}")


def ensure_can_read_subject(
    session: Session, principal: Principal, subject: Subject, *, as_missing: NotFound | None = None
) -> None:
    """404 (`as_missing`, by default the subject's own) unless the caller may see `subject`."""
    if not can_read_subject(session, principal, subject):
        raise as_missing or missing("subject", subject.id)


def ensure_can_write_subject(
    session: Session, principal: Principal, subject: Subject, *, as_missing: NotFound | None = None
) -> None:
    """Trainees write only their own subject; instructors those of their cohorts."""
    ensure_can_read_subject(session, principal, subject, as_missing=as_missing)


def can_see_cohort(session: Session, principal: Principal, cohort_id: int) -> bool:
    """Admins see every cohort, instructors those they teach, trainees their subject's."""
    if principal.role is UserRole.ADMIN:
        return True
    if principal.role is UserRole.INSTRUCTOR:
        return session.get(CohortInstructor, (cohort_id, principal.user.id)) is not None
    if principal.role is UserRole.RATER:
        return False
    subject = principal.user.subject
    return subject is not None and subject.cohort_id == cohort_id


def ensure_can_manage_cohort(session: Session, principal: Principal, cohort_id: int) -> None:
    """Admins manage every cohort, instructors those they teach, trainees none.

    A cohort the caller cannot see is 404; a trainee's own cohort is 403 (seen, not managed).
    """
    if not can_see_cohort(session, principal, cohort_id):
        raise missing("cohort", cohort_id)
    if principal.role is UserRole.TRAINEE:
        raise Forbidden("trainee accounts may not change the subjects of a cohort")
