"""Subjects: pseudonymous people who cut, in a cohort, optionally linked to a trainee account."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.services.accounts import audit
from forceskill.services.accounts.access import (
    Principal,
    ensure_can_manage_cohort,
    ensure_can_read_subject,
    missing,
    subject_visibility,
)
from forceskill.services.errors import Conflict, InvalidInput
from forceskill.services.pages import keyset_page
from forceskill.storage.models import Cohort, Subject, SubjectRole, User, UserRole
from forceskill.storage.queries import Page


def list_subjects(
    session: Session,
    principal: Principal,
    *,
    cohort_id: int | None = None,
    page: int = 1,
    page_size: int = 50,
    after: str | None = None,
) -> Page[Subject]:
    """The visible subjects by code: numbered pages, or keyset pages continuing `after`."""
    stmt = select(Subject).where(subject_visibility(principal))
    if cohort_id is not None:
        stmt = stmt.where(Subject.cohort_id == cohort_id)
    keys = (Subject.code, Subject.id)
    return keyset_page(session, stmt, keys, page=page, page_size=page_size, after=after)


def get_subject(session: Session, principal: Principal, subject_id: int) -> Subject:
    subject = session.get(Subject, subject_id)
    if subject is None:
        raise missing("subject", subject_id)
    ensure_can_read_subject(session, principal, subject)
    return subject


def code_taken(code: str) -> Conflict:
    """The one answer for a subject code in use, the same whichever cohort holds it and whether
    the caller may see it (codes are site-wide keys), naming neither."""
    return Conflict(f"a subject with code {code!r} already exists")


def _check_trainee_link(
    session: Session, principal: Principal, user_id: int | None, subject_id: int | None
) -> None:
    """`user_id` must be a trainee account not linked to another subject. Accounts are the
    admins' to see: to anyone else, an account that is not such a trainee reads as missing."""
    if user_id is None:
        return
    user = session.get(User, user_id)
    if user is None:
        raise missing("user", user_id)
    linked = session.scalar(select(Subject.id).where(Subject.user_id == user_id))
    taken = linked is not None and linked != subject_id
    if principal.role is not UserRole.ADMIN and (user.role is not UserRole.TRAINEE or taken):
        raise missing("user", user_id)
    if user.role is not UserRole.TRAINEE:
        raise InvalidInput("only a trainee account can be linked to a subject")
    if taken:
        raise Conflict(f"user {user_id} is already linked to another subject")


def create_subject(
    session: Session,
    principal: Principal,
    *,
    code: str,
    cohort_id: int,
    role: SubjectRole,
    user_id: int | None = None,
) -> Subject:
    if session.get(Cohort, cohort_id) is None:
        raise missing("cohort", cohort_id)
    ensure_can_manage_cohort(session, principal, cohort_id)
    if session.scalar(select(Subject.id).where(Subject.code == code)) is not None:
        raise code_taken(code)
    _check_trainee_link(session, principal, user_id, None)
    subject = Subject(code=code, cohort_id=cohort_id, role=role, user_id=user_id)
    session.add(subject)
    session.flush()
    audit.record(session, principal.user, "create", "subject", subject.id, code=code)
    return subject


def update_subject(
    session: Session,
    principal: Principal,
    subject_id: int,
    *,
    changes: dict[str, object],
) -> Subject:
    """Apply the given fields (code, cohort_id, role, user_id); unknown ones are refused."""
    subject = get_subject(session, principal, subject_id)
    ensure_can_manage_cohort(session, principal, subject.cohort_id)
    if "code" in changes and changes["code"] != subject.code:
        taken = session.scalar(select(Subject.id).where(Subject.code == changes["code"]))
        if taken is not None:
            raise code_taken(str(changes["code"]))
    if "cohort_id" in changes:
        cohort_id = changes["cohort_id"]
        if not isinstance(cohort_id, int) or session.get(Cohort, cohort_id) is None:
            raise missing("cohort", cohort_id)
        ensure_can_manage_cohort(session, principal, cohort_id)
    if "user_id" in changes:
        user_id = changes["user_id"]
        linking = user_id if isinstance(user_id, int) else None
        _check_trainee_link(session, principal, linking, subject.id)
    for field, value in changes.items():
        setattr(subject, field, value)
    session.flush()
    audit.record(session, principal.user, "update", "subject", subject.id, fields=sorted(changes))
    return subject
