"""Ingest leases: which server process analyses a bridge stream, so one does it at a time.

Any API process may store a bridge batch (``bridge.accept_batch``), but a stream's analysis
(counts -> newtons -> tare/drift -> incisions) keeps state and must run in one place. The
``ingest_lease`` row of a stream names its holder and an expiry: it is taken with one
conditional UPDATE (free, expired or already the caller's), so concurrent takers cannot both
win; the holder renews it with every flush and releases it when it has caught up, and a
holder that dies simply stops renewing, so another process takes over once it expires.
Expiry is judged by the taking process's clock, so hosts should keep their clocks within a
fraction of the lease time (NTP); a skew can only make a takeover early, never let two
processes write: a holder writes only while the lease row, locked, still bears its name.
"""

from __future__ import annotations

import os
import socket
from datetime import datetime, timedelta
from uuid import uuid4

from sqlalchemy import case, or_, select, text, update
from sqlalchemy.orm import Session

from forceskill.storage.base import utcnow
from forceskill.storage.models_ingest import IngestLease

LEASE_SECONDS = 10.0
"""How long a lease lasts without renewal: how long a dead holder's streams wait."""


def new_owner() -> str:
    """A name for this process's leases: host, pid and a random part (at most 64 characters)."""
    return f"{socket.gethostname()[:32]}:{os.getpid()}:{uuid4().hex[:12]}"


def take(session: Session, stream_pk: int, owner: str, ttl_s: float) -> bool:
    """Take or renew the stream's lease for ``ttl_s`` seconds; False if another holds it.

    One UPDATE whose condition is re-checked on the locked row (PostgreSQL) or under the
    write lock (SQLite), so of two processes racing for a free lease exactly one wins.
    """
    now = utcnow()
    free = or_(
        IngestLease.owner.is_(None), IngestLease.owner == owner, IngestLease.expires_at < now
    )
    taken_over = IngestLease.owner.is_not(None) & (IngestLease.owner != owner)  # expired
    result = session.execute(
        update(IngestLease)
        .where(IngestLease.stream_pk == stream_pk, free)
        .values(
            owner=owner,
            expires_at=now + timedelta(seconds=ttl_s),
            takeovers=IngestLease.takeovers + case((taken_over, 1), else_=0),
        )
        .execution_options(synchronize_session=False)
    )
    return result.rowcount == 1


def holds(session: Session, stream_pk: int, owner: str) -> bool:
    """Whether the lease still names ``owner``; locks the row until the transaction ends, so
    nobody can take it between this check and the caller's commit.

    Only the name is compared, not the expiry: a process that took an expired lease over
    wrote its own name, whatever the clocks say, while a lease that ran out unnoticed (a slow
    step) and was taken by nobody is still safely the caller's.
    """
    lease = session.scalar(
        select(IngestLease)
        .where(IngestLease.stream_pk == stream_pk)
        .with_for_update()
        .execution_options(populate_existing=True)
    )
    return lease is not None and lease.owner == owner


def extend(session: Session, stream_pk: int, owner: str, ttl_s: float | None) -> None:
    """Renew the caller's lease for ``ttl_s`` seconds, or release it (``None``)."""
    session.execute(
        update(IngestLease)
        .where(IngestLease.stream_pk == stream_pk, IngestLease.owner == owner)
        .values(
            owner=owner if ttl_s is not None else None,
            expires_at=utcnow() + timedelta(seconds=ttl_s) if ttl_s is not None else None,
        )
        .execution_options(synchronize_session=False)
    )


def recomputable_commit(session: Session) -> None:
    """Let this transaction commit without waiting for its WAL flush (PostgreSQL only).

    For the analysis' writes: they are recomputed from the stored chunks if a database crash
    loses them (processed_seq reverts with them, atomically), and the stream row they update
    is then locked for less time, so batches being stored wait less. Stored batches and
    everything acknowledged keep their synchronous commit.
    """
    if session.get_bind().dialect.name == "postgresql":
        session.execute(text("SET LOCAL synchronous_commit TO OFF"))


def expiry(session: Session, stream_pk: int) -> datetime | None:
    """When the stream's current lease runs out (None if it is free)."""
    lease = session.get(IngestLease, stream_pk, populate_existing=True)
    return None if lease is None or lease.owner is None else lease.expires_at
