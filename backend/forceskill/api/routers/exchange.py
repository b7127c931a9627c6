"""Import of an export document (the inverse of the trial and cohort JSON exports)."""

from __future__ import annotations

from fastapi import APIRouter

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.schemas.trials import ExportDocument, ImportResult, trial_read
from forceskill.services.catalog import exchange

router = APIRouter(tags=["exchange"])


@router.post(
    "/import", response_model=ImportResult, status_code=201, dependencies=[require_scope("write")]
)
def import_document(
    body: ExportDocument, principal: CurrentPrincipal, session: DbSession
) -> ImportResult:
    created = exchange.import_document(session, principal, body.model_dump(mode="json"))
    return ImportResult(trials=[trial_read(t) for t in created])
