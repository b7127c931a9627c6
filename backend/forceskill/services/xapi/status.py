"""What an admin sees of the outbox: how many statements wait, were sent or were refused."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from forceskill.services.accounts.access import Principal
from forceskill.services.xapi.config import current
from forceskill.storage.models import UserRole
from forceskill.storage.models_xapi import OutboxState, XapiStatement


@dataclass(frozen=True)
class OutboxStatus:
    """Counts per state, and the oldest waiting statement's age and last error."""

    enabled: bool
    counts: dict[str, int]
    oldest_pending_at: datetime | None
    oldest_pending_error: str | None


def outbox_status(session: Session, principal: Principal) -> OutboxStatus:
    """The outbox's state (admins only)."""
    principal.require_role(UserRole.ADMIN)
    rows = session.execute(
        select(XapiStatement.state, func.count()).group_by(XapiStatement.state)
    ).all()
    counts = {state.value: 0 for state in OutboxState} | {s.value: n for s, n in rows}
    oldest = session.execute(
        select(XapiStatement.created_at, XapiStatement.last_error)
        .where(XapiStatement.state == OutboxState.PENDING)
        .order_by(XapiStatement.id)
        .limit(1)
    ).first()
    return OutboxStatus(
        enabled=current() is not None,
        counts=counts,
        oldest_pending_at=oldest[0] if oldest else None,
        oldest_pending_error=oldest[1] if oldest else None,
    )
