"""Who is asking, and what they may see: the one place that decides visibility of subjects.

Scopes are checked where a request enters (each route declares its scope, `api.deps`); the
helpers here decide visibility and role only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from sqlalchemy import ColumnElement, select, true
from sqlalchemy.orm import Session

from forceskill.services.errors import Forbidden
from forceskill.storage.models import CohortInstructor, Subject, User, UserRole

SCOPES = ("read", "write", "ingest", "robot", "admin")
ROLE_SCOPES: dict[UserRole, frozenset[str]] = {
    UserRole.ADMIN: frozenset(SCOPES),
    UserRole.INSTRUCTOR: frozenset({"read", "write", "ingest", "robot"}),
    UserRole.TRAINEE: frozenset({"read", "write", "ingest"}),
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
    return Subject.user_id == user.id


def can_read_subject(session: Session, principal: Principal, subject: Subject) -> bool:
    stmt = select(Subject.id).where(Subject.id == subject.id, subject_visibility(principal))
    return session.scalar(stmt) is not None


def ensure_can_read_subject(session: Session, principal: Principal, subject: Subject) -> None:
    if not can_read_subject(session, principal, subject):
        raise Forbidden(f"you may not see subject {subject.code}")


def ensure_can_write_subject(session: Session, principal: Principal, subject: Subject) -> None:
    """Trainees write only their own subject; instructors those of their cohorts."""
    ensure_can_read_subject(session, principal, subject)


def ensure_can_manage_cohort(session: Session, principal: Principal, cohort_id: int) -> None:
    """Admins manage every cohort, instructors those they teach, trainees none."""
    if principal.role is UserRole.ADMIN:
        return
    if principal.role is UserRole.INSTRUCTOR:
        link = session.get(CohortInstructor, (cohort_id, principal.user.id))
        if link is not None:
            return
    raise Forbidden("you may not change subjects of this cohort")
