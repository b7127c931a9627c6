"""Schemas of the xAPI outbox's status."""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel


class OutboxStatusRead(BaseModel):
    enabled: bool
    counts: dict[str, int]
    oldest_pending_at: datetime | None
    oldest_pending_error: str | None
