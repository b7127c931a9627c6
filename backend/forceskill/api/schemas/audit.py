"""Schemas of the audit log."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel


class AuditRead(BaseModel):
    id: int
    at: datetime
    user_id: int | None
    user_email: str | None
    action: str
    entity: str
    entity_id: int | None
    details: dict[str, Any]
