"""The tables of live ingest: streams into trials, their recorded gaps and analysis leases."""

from __future__ import annotations

import enum
from datetime import datetime
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    Float,
    ForeignKey,
    Integer,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import Mapped, mapped_column, relationship

from forceskill.storage.base import Base, str_enum, utcnow
from forceskill.storage.models import Trial


class IngestSource(enum.StrEnum):
    SERIAL = "serial"
    BRIDGE = "bridge"


class IngestState(enum.StrEnum):
    RUNNING = "running"
    STOPPED = "stopped"
    COMPLETE = "complete"
    FAILED = "failed"


class IngestStream(Base):
    """One live recording into a trial: where it came from, how it was calibrated, counters."""

    __tablename__ = "ingest_stream"

    id: Mapped[int] = mapped_column(primary_key=True)
    stream_id: Mapped[str] = mapped_column(String(64), unique=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trial.id", ondelete="CASCADE"), index=True)
    user_id: Mapped[int | None] = mapped_column(ForeignKey("user_account.id", ondelete="SET NULL"))
    source: Mapped[IngestSource] = mapped_column(str_enum(IngestSource))
    state: Mapped[IngestState] = mapped_column(str_enum(IngestState))
    port: Mapped[str | None] = mapped_column(String(255))
    protocol: Mapped[str | None] = mapped_column(String(16))
    device_serial: Mapped[str | None] = mapped_column(String(64))
    firmware_version: Mapped[str | None] = mapped_column(String(32))
    calibration_id: Mapped[int | None] = mapped_column(
        ForeignKey("calibration.id", ondelete="SET NULL")
    )
    sensitivity_counts_per_n: Mapped[float] = mapped_column(Float)
    offset_counts: Mapped[float] = mapped_column(Float)
    nominal_calibration: Mapped[bool] = mapped_column(Boolean)
    incision_offset: Mapped[int] = mapped_column(Integer, default=0)
    settings: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    samples: Mapped[int] = mapped_column(Integer, default=0)
    last_seq: Mapped[int | None] = mapped_column(Integer)
    processed_seq: Mapped[int | None] = mapped_column(Integer)
    dropped_samples: Mapped[int] = mapped_column(Integer, default=0)
    crc_errors: Mapped[int] = mapped_column(Integer, default=0)
    malformed: Mapped[int] = mapped_column(Integer, default=0)
    garbage_bytes: Mapped[int] = mapped_column(Integer, default=0)
    reconnects: Mapped[int] = mapped_column(Integer, default=0)
    incisions: Mapped[int] = mapped_column(Integer, default=0)
    warnings: Mapped[list[dict[str, Any]]] = mapped_column(JSON, default=list)
    error: Mapped[str | None] = mapped_column(Text)
    started_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)
    ended_at: Mapped[datetime | None]

    trial: Mapped[Trial] = relationship()
    gaps: Mapped[list[IngestGap]] = relationship(
        back_populates="stream", order_by="IngestGap.first_missing", cascade="all, delete-orphan"
    )


class IngestGap(Base):
    """Samples a stream lost: host sequence numbers first_missing .. first_missing + count - 1."""

    __tablename__ = "ingest_gap"
    __table_args__ = (UniqueConstraint("stream_pk", "first_missing"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    stream_pk: Mapped[int] = mapped_column(ForeignKey("ingest_stream.id", ondelete="CASCADE"))
    first_missing: Mapped[int] = mapped_column(Integer)
    count: Mapped[int] = mapped_column(Integer)
    reason: Mapped[str] = mapped_column(String(32))
    estimated: Mapped[bool] = mapped_column(Boolean, default=False)
    recorded_at: Mapped[datetime] = mapped_column(default=utcnow)

    stream: Mapped[IngestStream] = relationship(back_populates="gaps")


class IngestLease(Base):
    """Which server process analyses a stream's stored batches, and until when.

    Taken and renewed by one conditional UPDATE (free, expired or already held by the caller),
    so two processes never analyse one stream at once; a dead holder's lease expires and
    another process takes it over (``takeovers`` counts those hand-overs).
    """

    __tablename__ = "ingest_lease"

    stream_pk: Mapped[int] = mapped_column(
        ForeignKey("ingest_stream.id", ondelete="CASCADE"), primary_key=True
    )
    owner: Mapped[str | None] = mapped_column(String(64))
    expires_at: Mapped[datetime | None]
    takeovers: Mapped[int] = mapped_column(Integer, default=0)
