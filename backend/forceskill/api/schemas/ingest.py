"""Live ingest schemas: serial ports, ingest sessions and their status, bridge batches."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from pydantic import BaseModel, Field, model_validator

from forceskill.api.schemas.common import ORMModel, StrictInput
from forceskill.instrument.sample_block import MAX_SEQ
from forceskill.services.ingest import StreamStatus
from forceskill.services.ingest.bridge import MAX_BATCH_SAMPLES
from forceskill.storage.models_ingest import IngestSource, IngestState

Seq = Annotated[int, Field(strict=True, ge=0, le=MAX_SEQ)]
"""A sequence number or counter: what the stream's INTEGER columns hold (see ``MAX_SEQ``)."""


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

    trial_id: int = Field(strict=True, ge=1, le=MAX_SEQ)
    port: str = Field(min_length=1, max_length=255)
    protocol: Literal["auto", "framed", "text"] = "auto"
    incisions_per_trial: int = Field(default=12, strict=True, ge=1, le=100)
    window_samples: int = Field(default=120, strict=True, ge=10, le=10_000)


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


class InstrumentRef(BaseModel):
    id: int
    name: str | None
    serial: str | None


class CalibrationUsed(BaseModel):
    """The calibration a stream converts counts with; ``nominal`` when no load test is used."""

    id: int | None
    sensitivity_counts_per_n: float
    offset_counts: float
    nominal: bool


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
    instrument: InstrumentRef | None = Field(
        description="the instrument registered under the connected device's serial number"
    )
    calibration: CalibrationUsed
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
            instrument=status.device["instrument"],
            calibration=status.device["calibration"],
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
    first_missing: Seq
    count: int = Field(strict=True, ge=1, le=MAX_SEQ)
    reason: str = Field(min_length=1, max_length=32, pattern=r"^[a-z_]+$")
    estimated: bool = False

    @model_validator(mode="after")
    def _within_range(self) -> BridgeGap:
        if self.first_missing + self.count - 1 > MAX_SEQ:
            raise ValueError(f"a gap must end at a sequence number <= {MAX_SEQ}")
        return self


class BridgeDevice(StrictInput):
    port: str | None = Field(default=None, max_length=255)
    protocol: str | None = Field(default=None, max_length=16)
    serial_number: str | None = Field(default=None, max_length=64)
    firmware_version: str | None = Field(default=None, max_length=32)


class BridgeCounters(StrictInput):
    crc_errors: Seq = 0
    malformed: Seq = 0
    garbage_bytes: Seq = 0
    reconnects: Seq = 0


Code = Annotated[int, Field(strict=True, ge=0, lt=2**28)]
SampleRow = tuple[
    Seq,
    Annotated[int, Field(strict=True, ge=0, lt=2**63)] | None,
    Code,
    Code,
    Annotated[int, Field(strict=True, ge=0, lt=256)],
]
"""``[seq, t_us, active, reference, errors]``: JSON integers only (no floats, bools), each in
its range (28-bit LDC1612 codes, 8 error bits, device time in microseconds)."""


class BridgeBatchHeader(StrictInput):
    """A batch without its samples: the JSON header of a binary batch, whose samples follow
    as one block (``services.ingest.bridge.binary_batch``).

    ``first_seq`` (the first sample's seq) and ``stream_id`` identify the batch: a resent batch
    is acknowledged again without being stored twice. ``gaps`` are losses the bridge's reader
    saw up to this batch; ``counters`` its reader's cumulative counters.
    """

    type: Literal["batch"] = "batch"
    stream_id: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9._:-]+$")
    trial_id: int = Field(strict=True, ge=1, le=MAX_SEQ)
    first_seq: Seq
    gaps: list[BridgeGap] = Field(default_factory=list, max_length=1000)
    device: BridgeDevice | None = None
    counters: BridgeCounters | None = None


class BridgeBatch(BridgeBatchHeader):
    """One batch from a bridge as JSON text: rows ``[seq, t_us, active, reference, errors]``,
    seq rising (see :class:`BridgeBatchHeader`)."""

    samples: list[SampleRow] = Field(min_length=1, max_length=MAX_BATCH_SAMPLES)


class BridgeAck(BaseModel):
    type: Literal["ack"] = "ack"
    stream_id: str
    first_seq: int
    n_samples: int
    duplicate: bool


class RecordingRead(BaseModel):
    """A recording trial with its running (else newest) session: what a station resumes."""

    trial_id: int
    trial_label: str
    subject_code: str
    incisions: int = Field(description="incisions stored so far")
    incisions_per_trial: int
    session_id: int = Field(description="the running session, else the newest one")
    source: IngestSource
    state: IngestState
    live: bool = Field(description="this server reads the session now")
    started_by_you: bool
    started_at: datetime
    samples: int = Field(description="samples stored by all the trial's sessions")
    ended_reason: str | None = Field(
        description="why the newest session ended (a server's stop of an abandoned one)"
    )


class RecordingDiscard(StrictInput):
    """Discard a recording trial with what it recorded, confirming how many incisions go."""

    incisions: int = Field(
        strict=True, ge=0, le=100, description="the trial's incisions as the caller saw them"
    )
