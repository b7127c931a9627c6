"""Cohorts (groups of subjects taught together) and their instructors."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal, can_see_cohort, missing
from forceskill.services.errors import Conflict
from forceskill.storage.models import Cohort, CohortInstructor, User, UserRole


def visible_cohorts(session: Session, principal: Principal) -> list[Cohort]:
    stmt = select(Cohort).order_by(Cohort.id)
    if principal.role is UserRole.INSTRUCTOR:
        stmt = stmt.join(CohortInstructor).where(CohortInstructor.user_id == principal.user.id)
    elif principal.role is UserRole.TRAINEE:
        subject = principal.user.subject
        if subject is None:
            return []
        stmt = stmt.where(Cohort.id == subject.cohort_id)
    return list(session.scalars(stmt))


def get_cohort(session: Session, principal: Principal, cohort_id: int) -> Cohort:
    cohort = session.get(Cohort, cohort_id)
    if cohort is None or not can_see_cohort(session, principal, cohort_id):
        raise missing("cohort", cohort_id)
    return cohort


def name_taken(name: str) -> Conflict:
    """The one answer for a cohort name in use, the same whether the caller may see that
    cohort or not (names are site-wide keys), never its id."""
    return Conflict(f"a cohort named {name!r} already exists")


def create_cohort(
    session: Session,
    principal: Principal,
    *,
    name: str,
    description: str = "",
    is_reference: bool = False,
) -> Cohort:
    """Admins and instructors create cohorts; an instructor teaches the cohort they create."""
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    if session.scalar(select(Cohort.id).where(Cohort.name == name)) is not None:
        raise name_taken(name)
    cohort = Cohort(name=name, description=description, is_reference=is_reference)
    session.add(cohort)
    session.flush()
    if principal.role is UserRole.INSTRUCTOR:
        session.add(CohortInstructor(cohort_id=cohort.id, user_id=principal.user.id))
    audit.record(session, principal.user, "create", "cohort", cohort.id, name=name)
    return cohort


def assign_instructor(session: Session, actor: User | None, cohort: Cohort, user: User) -> None:
    """Let `user` (an instructor) see and manage the subjects of `cohort`; idempotent."""
    if session.get(CohortInstructor, (cohort.id, user.id)) is None:
        session.add(CohortInstructor(cohort_id=cohort.id, user_id=user.id))
        session.flush()
        audit.record(session, actor, "assign", "cohort", cohort.id, instructor=user.id)
