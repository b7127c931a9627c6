"""The audit log (admins only): who changed what, when."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.paging import PageParams, page_response
from forceskill.api.schemas.audit import AuditRead
from forceskill.api.schemas.common import Page, PlainText
from forceskill.services.accounts import audit_log
from forceskill.storage.models import AuditEntry

router = APIRouter(prefix="/audit", tags=["audit"])


@router.get("", response_model=Page[AuditRead], dependencies=[require_scope("admin")])
def list_audit(
    principal: CurrentPrincipal,
    session: DbSession,
    paging: PageParams,
    entity: Annotated[PlainText | None, Query(max_length=32)] = None,
    action: Annotated[PlainText | None, Query(max_length=32)] = None,
    user_id: int | None = None,
) -> Page[AuditRead]:
    """Newest first; filter by entity (e.g. ``user``), action (e.g. ``revoke``) or user id;
    follow ``next_after`` (keyset) or number the pages."""
    result = audit_log.list_entries(
        session,
        principal,
        entity=entity,
        action=action,
        user_id=user_id,
        page=paging.page,
        page_size=paging.page_size,
        after=paging.after,
    )
    return page_response(result, _audit_read)


def _audit_read(row: tuple[AuditEntry, str | None]) -> AuditRead:
    e, email = row
    return AuditRead(
        id=e.id,
        at=e.at,
        user_id=e.user_id,
        user_email=email,
        action=e.action,
        entity=e.entity,
        entity_id=e.entity_id,
        details=e.details or {},
    )
