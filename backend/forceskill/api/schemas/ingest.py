"""Live ingest schemas: serial ports, ingest sessions and their status, bridge batches."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, Field, StrictInt

from forceskill.api.schemas.common import ORMModel, StrictInput
from forceskill.services.ingest import StreamStatus
from forceskill.storage.models import IngestSource, IngestState


class SerialPortRead(BaseModel):
    device: str
    description: str
    hwid: str
    vid: int | None
    pid: int | None
    serial_number: str | None
    manufacturer: str | None
    product: str | None
    looks_like_scalpel: bool


class IngestSessionCreate(StrictInput):
    """Start reading a local serial port (or ``"emulator"``) into a recording trial."""

    trial_id: int
    port: str = Field(min_length=1, max_length=255)
    protocol: Literal["auto", "framed", "text"] = "auto"
    incisions_per_trial: int = Field(default=12, ge=1, le=100)
    window_samples: int = Field(default=120, ge=10, le=10_000)


class GapRead(ORMModel):
    first_missing: int
    count: int
    reason: str
    estimated: bool


class WarningRead(BaseModel):
    kind: str
    seq: int
    value: float
    message: str


class IngestSessionRead(BaseModel):
    """An ingest session (stream) with its counters; ``live`` if this server runs it now."""

    id: int
    stream_id: str
    trial_id: int
    source: IngestSource
    state: IngestState
    live: bool
    port: str | None
    protocol: str | None
    device_serial: str | None
    firmware_version: str | None
    calibration_id: int | None
    sensitivity_counts_per_n: float
    nominal_calibration: bool
    samples: int
    rate_hz: float | None
    last_seq: int | None = Field(description="last stored (acknowledged) sequence number")
    processed_seq: int | None = Field(description="last sequence number segmented so far")
    dropped_samples: int
    gaps: list[GapRead]
    crc_errors: int
    malformed: int
    garbage_bytes: int
    reconnects: int
    incisions: int = Field(description="incisions of the trial so far (all its streams)")
    incisions_per_trial: int
    warnings: list[WarningRead]
    error: str | None
    started_at: datetime
    ended_at: datetime | None

    @classmethod
    def of(cls, status: StreamStatus) -> IngestSessionRead:
        s = status.stream
        return cls(
            id=s.id,
            stream_id=s.stream_id,
            trial_id=s.trial_id,
            source=s.source,
            state=s.state,
            live=status.live,
            port=s.port,
            protocol=s.protocol,
            device_serial=s.device_serial,
            firmware_version=s.firmware_version,
            calibration_id=s.calibration_id,
            sensitivity_counts_per_n=s.sensitivity_counts_per_n,
            nominal_calibration=s.nominal_calibration,
            samples=s.samples,
            rate_hz=status.rate_hz,
            last_seq=s.last_seq,
            processed_seq=s.processed_seq,
            dropped_samples=s.dropped_samples,
            gaps=[GapRead.model_validate(g) for g in s.gaps],
            crc_errors=s.crc_errors,
            malformed=s.malformed,
            garbage_bytes=s.garbage_bytes,
            reconnects=s.reconnects,
            incisions=status.trial_incisions,
            incisions_per_trial=int(s.settings.get("incisions_per_trial", 12)),
            warnings=[WarningRead.model_validate(w) for w in s.warnings],
            error=s.error,
            started_at=s.started_at,
            ended_at=s.ended_at,
        )


class BridgeGap(StrictInput):
    first_missing: int = Field(ge=0)
    count: int = Field(ge=1)
    reason: str = Field(min_length=1, max_length=32)
    estimated: bool = False


class BridgeDevice(StrictInput):
    port: str | None = Field(default=None, max_length=255)
    protocol: str | None = Field(default=None, max_length=16)
    serial_number: str | None = Field(default=None, max_length=64)
    firmware_version: str | None = Field(default=None, max_length=32)


class BridgeCounters(StrictInput):
    crc_errors: int = Field(default=0, ge=0)
    malformed: int = Field(default=0, ge=0)
    garbage_bytes: int = Field(default=0, ge=0)
    reconnects: int = Field(default=0, ge=0)


SampleRow = tuple[StrictInt, StrictInt | None, StrictInt, StrictInt, StrictInt]
"""``[seq, t_us, active, reference, errors]``; strict: JSON integers only (no floats, bools)."""


class BridgeBatch(StrictInput):
    """One batch from a bridge: rows ``[seq, t_us, active, reference, errors]``, seq rising.

    ``first_seq`` (the first row's seq) and ``stream_id`` identify the batch: a resent batch
    is acknowledged again without being stored twice. ``gaps`` are losses the bridge's reader
    saw up to this batch; ``counters`` its reader's cumulative counters.
    """

    type: Literal["batch"] = "batch"
    stream_id: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9._:-]+$")
    trial_id: int
    first_seq: int = Field(ge=0)
    samples: list[SampleRow] = Field(min_length=1, max_length=20_000)
    gaps: list[BridgeGap] = Field(default_factory=list, max_length=1000)
    device: BridgeDevice | None = None
    counters: BridgeCounters | None = None


class BridgeAck(BaseModel):
    type: Literal["ack"] = "ack"
    stream_id: str
    first_seq: int
    n_samples: int
    duplicate: bool


class SocketError(BaseModel):
    """Sent before the server closes a WebSocket for a reason the client must act on."""

    type: Literal["error"] = "error"
    code: str
    message: str
    first_seq: int | None = None
