"""The audit log: every state-changing service call records who, what and when."""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from forceskill.storage.models import AuditEntry, User


def record(
    session: Session,
    actor: User | None,
    action: str,
    entity: str,
    entity_id: int | None,
    **details: Any,
) -> None:
    """Add an audit row in the caller's transaction (it commits or rolls back with the change)."""
    session.add(
        AuditEntry(
            user_id=actor.id if actor else None,
            action=action,
            entity=entity,
            entity_id=entity_id,
            details=details,
        )
    )
