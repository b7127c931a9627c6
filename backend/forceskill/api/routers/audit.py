"""The audit log (admins only): who changed what, when."""

from __future__ import annotations

from fastapi import APIRouter, Query

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.schemas.audit import AuditRead
from forceskill.api.schemas.common import Page
from forceskill.services.accounts import audit_log

router = APIRouter(prefix="/audit", tags=["audit"])


@router.get("", response_model=Page[AuditRead], dependencies=[require_scope("admin")])
def list_audit(
    principal: CurrentPrincipal,
    session: DbSession,
    entity: str | None = Query(None, max_length=32),
    action: str | None = Query(None, max_length=32),
    user_id: int | None = None,
    page: int = Query(1, ge=1, le=10**6),
    page_size: int = Query(50, ge=1, le=500),
) -> Page[AuditRead]:
    """Newest first; filter by entity (e.g. ``user``), action (e.g. ``revoke``) or user id."""
    result = audit_log.list_entries(
        session,
        principal,
        entity=entity,
        action=action,
        user_id=user_id,
        page=page,
        page_size=page_size,
    )
    items = [
        AuditRead(
            id=e.id,
            at=e.at,
            user_id=e.user_id,
            user_email=email,
            action=e.action,
            entity=e.entity,
            entity_id=e.entity_id,
            details=e.details or {},
        )
        for e, email in result.items
    ]
    return Page(items=items, total=result.total, page=result.page, page_size=result.page_size)
