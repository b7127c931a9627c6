"""The outbox table's operations: add a statement with its event, then claim, acknowledge or
schedule again as the sender delivers it. Callers own the transactions."""

from __future__ import annotations

import uuid
from collections.abc import Callable
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import or_, select, update
from sqlalchemy.orm import Session

from forceskill.services.xapi.config import XapiConfig, current
from forceskill.storage.base import utcnow
from forceskill.storage.models_xapi import OutboxState, XapiStatement

MAX_ERROR = 500
Builder = Callable[[str, datetime, str], dict[str, Any]]


def add(session: Session, verb: str, subject_id: int, build: Builder) -> XapiStatement | None:
    """Write the statement ``build(id, now, site_url)`` in the caller's transaction, its id
    fixed now; nothing when xAPI is off (no endpoint configured)."""
    config = current()
    if config is None:
        return None
    statement_id, now = str(uuid.uuid4()), utcnow()
    row = XapiStatement(
        statement_id=statement_id,
        verb=verb,
        statement=build(statement_id, now, config.site_url),
        subject_id=subject_id,
        state=OutboxState.PENDING,
        attempts=0,
        next_attempt_at=now,
        created_at=now,
    )
    session.add(row)
    session.flush()
    return row


def _sendable(now: datetime) -> Any:
    return (
        (XapiStatement.state == OutboxState.PENDING)
        & (XapiStatement.next_attempt_at <= now)
        & or_(XapiStatement.claimed_until.is_(None), XapiStatement.claimed_until < now)
    )


def ready_ids(session: Session, now: datetime, limit: int) -> list[int]:
    """The oldest pending statements due now that no live sender holds."""
    query = select(XapiStatement.id).where(_sendable(now)).order_by(XapiStatement.id).limit(limit)
    return list(session.scalars(query))


def claim(
    session: Session, row_id: int, now: datetime, config: XapiConfig
) -> dict[str, Any] | None:
    """Hold a due statement for this sender for its lease; its body, or None if another has it."""
    held = session.execute(
        update(XapiStatement)
        .where(XapiStatement.id == row_id, _sendable(now))
        .values(claimed_until=now + timedelta(seconds=config.lease_s))
    )
    if held.rowcount != 1:  # type: ignore[attr-defined]
        return None
    return session.get_one(XapiStatement, row_id).statement


def acknowledged(session: Session, row_id: int) -> None:
    """The LRS stored the statement (or already had it): it is sent, never to be sent again."""
    if (row := session.get(XapiStatement, row_id)) is None:
        return  # erased with its subject while it was being sent
    row.state, row.sent_at, row.claimed_until = OutboxState.SENT, utcnow(), None
    row.attempts += 1
    session.flush()


def rejected(session: Session, row_id: int, reason: str) -> None:
    """The LRS refused the statement itself (invalid, or another under its id): kept with
    the reason, not resent."""
    if (row := session.get(XapiStatement, row_id)) is None:
        return
    row.state, row.claimed_until, row.last_error = OutboxState.REJECTED, None, reason[:MAX_ERROR]
    row.attempts += 1
    session.flush()


def failed(session: Session, row_id: int, reason: str, config: XapiConfig) -> None:
    """The LRS was unreachable or answered an error: try again after the back-off."""
    if (row := session.get(XapiStatement, row_id)) is None:
        return
    row.attempts += 1
    row.claimed_until, row.last_error = None, reason[:MAX_ERROR]
    row.next_attempt_at = utcnow() + timedelta(seconds=config.backoff_after(row.attempts))
    session.flush()
