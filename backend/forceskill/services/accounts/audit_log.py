"""Reading the audit log (admins only): newest first, filtered by entity, action or user."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.services.accounts.access import Principal
from forceskill.services.pages import keyset_page
from forceskill.storage.models import AuditEntry, User, UserRole
from forceskill.storage.queries import Page


def list_entries(
    session: Session,
    principal: Principal,
    *,
    entity: str | None = None,
    action: str | None = None,
    user_id: int | None = None,
    page: int = 1,
    page_size: int = 50,
    after: str | None = None,
) -> Page[tuple[AuditEntry, str | None]]:
    """One page of audit rows, newest first (keyset pages continue `after`), each with the
    acting user's email (None: system).

    Raises
    ------
    Forbidden
        The caller is not an admin, or the credential lacks the ``admin`` scope.
    """
    principal.require_role(UserRole.ADMIN)
    principal.require_scope("admin")
    stmt = select(AuditEntry)
    if entity:
        stmt = stmt.where(AuditEntry.entity == entity)
    if action:
        stmt = stmt.where(AuditEntry.action == action)
    if user_id is not None:
        stmt = stmt.where(AuditEntry.user_id == user_id)
    result = keyset_page(
        session,
        stmt,
        (AuditEntry.id,),
        page=page,
        page_size=page_size,
        after=after,
        descending=True,
    )
    actors = {e.user_id for e in result.items if e.user_id is not None}
    emails = dict(session.execute(select(User.id, User.email).where(User.id.in_(actors))).all())
    return Page(
        items=[(e, emails.get(e.user_id)) for e in result.items],
        total=result.total,
        page=result.page,
        page_size=result.page_size,
        next_after=result.next_after,
    )
