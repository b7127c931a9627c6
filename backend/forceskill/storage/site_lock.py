"""A named lock held to the end of the current write transaction, across server processes.

For a check-then-insert over the whole site (the video quota): two processes on PostgreSQL
would each read the total before the other's row commits and both pass. PostgreSQL takes a
transaction-scoped advisory lock; SQLite needs none, a write transaction there already holds the
database's one write lock from its ``BEGIN IMMEDIATE`` (`engine`).
"""

from __future__ import annotations

import hashlib

from sqlalchemy import text
from sqlalchemy.orm import Session


def lock_key(name: str) -> int:
    """A stable signed 64-bit key for `name` (advisory locks are keyed by bigint)."""
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "big", signed=True)


def hold(session: Session, name: str) -> None:
    """Wait for, then hold until commit or rollback, the site-wide lock `name`."""
    if session.get_bind().dialect.name == "postgresql":
        session.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": lock_key(name)})
