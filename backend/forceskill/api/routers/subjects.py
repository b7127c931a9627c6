"""Subjects: list (filtered by cohort), read, create, update, export."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter
from fastapi.responses import PlainTextResponse

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.downloads import XLSX_RESPONSE, workbook_response
from forceskill.api.paging import PageParams, page_response
from forceskill.api.schemas.catalog import SubjectCreate, SubjectRead, SubjectUpdate
from forceskill.api.schemas.common import Page
from forceskill.api.schemas.trials import ExportDocument
from forceskill.services.catalog import exchange, subjects, trials
from forceskill.services.exports import workbook

router = APIRouter(prefix="/subjects", tags=["subjects"])


@router.get("", response_model=Page[SubjectRead], dependencies=[require_scope("read")])
def list_subjects(
    principal: CurrentPrincipal,
    session: DbSession,
    paging: PageParams,
    cohort_id: int | None = None,
) -> Page[SubjectRead]:
    """Visible subjects by code; follow ``next_after`` (keyset) or number the pages."""
    result = subjects.list_subjects(
        session,
        principal,
        cohort_id=cohort_id,
        page=paging.page,
        page_size=paging.page_size,
        after=paging.after,
    )
    return page_response(result, SubjectRead.model_validate)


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


@router.get(
    "/{subject_id}/export",
    response_model=ExportDocument,
    responses=XLSX_RESPONSE,
    dependencies=[require_scope("read")],
)
def export_subject(
    subject_id: int,
    principal: CurrentPrincipal,
    session: DbSession,
    format: Literal["json", "csv", "xlsx"] = "json",
) -> object:
    """Every trial of a subject you may see: JSON that imports back unchanged, CSV, or an
    Excel workbook."""
    subject = subjects.get_subject(session, principal, subject_id)
    rows = trials.list_trials(session, principal, subject_id=subject.id, page_size=10**6).items
    if format == "csv":
        return PlainTextResponse(exchange.export_csv(rows), media_type="text/csv")
    if format == "xlsx":
        return workbook_response(workbook.trials_workbook(session, rows), f"subject-{subject.code}")
    return exchange.export_document(subject.cohort, rows)
