"""Cohorts, and the export of a whole cohort as JSON or CSV."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter
from fastapi.responses import PlainTextResponse

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.downloads import XLSX_RESPONSE, workbook_response
from forceskill.api.schemas.catalog import CohortCreate, CohortRead
from forceskill.api.schemas.trials import ExportDocument
from forceskill.services.catalog import cohorts, exchange, trials
from forceskill.services.exports import workbook

router = APIRouter(prefix="/cohorts", tags=["cohorts"])


@router.get("", response_model=list[CohortRead], dependencies=[require_scope("read")])
def list_cohorts(principal: CurrentPrincipal, session: DbSession) -> list[CohortRead]:
    return [CohortRead.model_validate(c) for c in cohorts.visible_cohorts(session, principal)]


@router.post("", response_model=CohortRead, status_code=201, dependencies=[require_scope("write")])
def create_cohort(
    body: CohortCreate, principal: CurrentPrincipal, session: DbSession
) -> CohortRead:
    cohort = cohorts.create_cohort(session, principal, **body.model_dump())
    return CohortRead.model_validate(cohort)


@router.get("/{cohort_id}", response_model=CohortRead, dependencies=[require_scope("read")])
def read_cohort(cohort_id: int, principal: CurrentPrincipal, session: DbSession) -> CohortRead:
    return CohortRead.model_validate(cohorts.get_cohort(session, principal, cohort_id))


@router.get(
    "/{cohort_id}/export",
    response_model=ExportDocument,
    responses=XLSX_RESPONSE,
    dependencies=[require_scope("read")],
)
def export_cohort(
    cohort_id: int,
    principal: CurrentPrincipal,
    session: DbSession,
    format: Literal["json", "csv", "xlsx"] = "json",
) -> object:
    """Every trial of the cohort you may see: JSON that imports back unchanged, CSV, or an
    Excel workbook."""
    cohort = cohorts.get_cohort(session, principal, cohort_id)
    rows = trials.list_trials(session, principal, cohort_id=cohort.id, page_size=10**6).items
    if format == "csv":
        return PlainTextResponse(exchange.export_csv(rows), media_type="text/csv")
    if format == "xlsx":
        return workbook_response(workbook.trials_workbook(session, rows), f"cohort-{cohort.name}")
    return exchange.export_document(cohort, rows)
