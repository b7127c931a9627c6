"""Subjects: list (filtered by cohort), read, create, update."""

from __future__ import annotations

from fastapi import APIRouter, Query

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.schemas.catalog import SubjectCreate, SubjectRead, SubjectUpdate
from forceskill.api.schemas.common import Page
from forceskill.services.catalog import subjects

router = APIRouter(prefix="/subjects", tags=["subjects"])


@router.get("", response_model=Page[SubjectRead], dependencies=[require_scope("read")])
def list_subjects(
    principal: CurrentPrincipal,
    session: DbSession,
    cohort_id: int | None = None,
    page: int = Query(1, ge=1, le=10**6),
    page_size: int = Query(50, ge=1, le=500),
) -> Page[SubjectRead]:
    result = subjects.list_subjects(
        session, principal, cohort_id=cohort_id, page=page, page_size=page_size
    )
    return Page[SubjectRead](
        items=[SubjectRead.model_validate(s) for s in result.items],
        total=result.total,
        page=result.page,
        page_size=result.page_size,
    )


@router.post("", response_model=SubjectRead, status_code=201, dependencies=[require_scope("write")])
def create_subject(
    body: SubjectCreate, principal: CurrentPrincipal, session: DbSession
) -> SubjectRead:
    return SubjectRead.model_validate(
        subjects.create_subject(session, principal, **body.model_dump())
    )


@router.get("/{subject_id}", response_model=SubjectRead, dependencies=[require_scope("read")])
def read_subject(subject_id: int, principal: CurrentPrincipal, session: DbSession) -> SubjectRead:
    return SubjectRead.model_validate(subjects.get_subject(session, principal, subject_id))


@router.patch("/{subject_id}", response_model=SubjectRead, dependencies=[require_scope("write")])
def update_subject(
    subject_id: int, body: SubjectUpdate, principal: CurrentPrincipal, session: DbSession
) -> SubjectRead:
    changes = body.model_dump(exclude_unset=True)
    subject = subjects.update_subject(session, principal, subject_id, changes=changes)
    return SubjectRead.model_validate(subject)
