"""The xAPI outbox: each statement written in the transaction of its event, sent afterwards.

A statement's id and body are fixed when its row is written, so a resend after an outage or a
crash is the same statement and the learning record store keeps it once (PUT by id).
"""

from __future__ import annotations

import enum
from datetime import datetime
from typing import Any

from sqlalchemy import JSON, ForeignKey, Integer, String
from sqlalchemy.orm import Mapped, mapped_column

from forceskill.storage.base import Base, str_enum, utcnow


class OutboxState(enum.StrEnum):
    """Where a statement stands: waiting to be sent, acknowledged by the LRS, or refused by it."""

    PENDING = "pending"
    SENT = "sent"
    REJECTED = "rejected"


class XapiStatement(Base):
    """One statement for the LRS with its delivery state.

    ``next_attempt_at`` delays a retry (exponential back-off); ``claimed_until`` is the lease of
    the sender sending it now, so two server processes do not send it at once; ``subject_id``
    is the learner it is about (erasing the subject removes their statements).
    """

    __tablename__ = "xapi_statement"

    id: Mapped[int] = mapped_column(primary_key=True)
    statement_id: Mapped[str] = mapped_column(String(36), unique=True)
    verb: Mapped[str] = mapped_column(String(32))
    statement: Mapped[dict[str, Any]] = mapped_column(JSON)
    subject_id: Mapped[int | None] = mapped_column(
        ForeignKey("subject.id", ondelete="CASCADE"), index=True
    )
    state: Mapped[OutboxState] = mapped_column(str_enum(OutboxState), index=True)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    next_attempt_at: Mapped[datetime] = mapped_column(default=utcnow)
    claimed_until: Mapped[datetime | None]
    last_error: Mapped[str | None] = mapped_column(String(500))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    sent_at: Mapped[datetime | None]
