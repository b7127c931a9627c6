"""What every ingest path shares: who may record, the stream row, its calibration, its status.

A stream (``ingest_stream``) is one continuous recording into one trial, from a serial port the
server reads or from a bridge. Its calibration is chosen when it starts, from the device that is
actually connected (:mod:`forceskill.services.ingest.devices`), and stored with it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sqlalchemy.orm import Session

from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal, can_read_subject, missing
from forceskill.services.errors import Conflict, NotFound
from forceskill.services.ingest.devices import DeviceCalibration
from forceskill.services.ingest.pipeline import PipelineSettings
from forceskill.storage.models import Trial, TrialStatus
from forceskill.storage.models_ingest import IngestLease, IngestSource, IngestState, IngestStream

EMULATOR_PORT = "emulator"
"""The pseudo-port that makes the server start ``scalpel-emu`` and read its pty."""


@dataclass(frozen=True)
class StreamStatus:
    """A stream's stored row with what only the running process knows."""

    stream: IngestStream
    live: bool
    rate_hz: float | None
    trial_incisions: int
    device: dict[str, Any]


def ensure_can_ingest(session: Session, principal: Principal, trial: Trial) -> None:
    """The ``ingest`` scope and a subject the caller may see (trainees: their own); a trial the
    caller may not see answers as a missing one (404, no names)."""
    principal.require_scope("ingest")
    if not can_read_subject(session, principal, trial.subject):
        raise missing("trial", trial.id)


def trial_for_ingest(session: Session, principal: Principal, trial_id: int) -> Trial:
    """A recording trial the caller may record into."""
    trial = session.get(Trial, trial_id)
    if trial is None:
        raise NotFound(f"no trial with id {trial_id}")
    ensure_can_ingest(session, principal, trial)
    if trial.status is not TrialStatus.RECORDING:
        raise Conflict(f"trial {trial.label} is {trial.status.value}; start a new trial to record")
    return trial


def stream_for(session: Session, principal: Principal, stream_pk: int) -> IngestStream:
    """A stream of a trial the caller may record into."""
    stream = session.get(IngestStream, stream_pk)
    if stream is None:
        raise NotFound(f"no ingest session with id {stream_pk}")
    ensure_can_ingest(session, principal, stream.trial)
    return stream


def new_stream(
    session: Session,
    principal: Principal,
    trial: Trial,
    calibration: DeviceCalibration,
    *,
    stream_id: str,
    source: IngestSource,
    settings: PipelineSettings,
    port: str | None = None,
    protocol: str | None = None,
) -> IngestStream:
    """Store a running stream with the connected device's calibration (audited), and its free
    analysis lease (:mod:`forceskill.services.ingest.lease`)."""
    calibration.apply_to(trial)
    stream = IngestStream(
        stream_id=stream_id,
        trial_id=trial.id,
        user_id=principal.user.id,
        source=source,
        state=IngestState.RUNNING,
        port=port,
        protocol=protocol,
        device_serial=calibration.device_serial,
        firmware_version=calibration.firmware_version,
        calibration_id=calibration.calibration_id,
        sensitivity_counts_per_n=calibration.sensitivity_counts_per_n,
        offset_counts=calibration.offset_counts,
        nominal_calibration=calibration.nominal,
        incision_offset=len(trial.incisions),
        settings=settings.to_dict(),
        warnings=calibration.warnings(),
    )
    session.add(stream)
    session.flush()
    session.add(IngestLease(stream_pk=stream.id, takeovers=0))
    audit.record(
        session, principal.user, "start", "ingest_stream", stream.id, trial=trial.id, source=source
    )
    return stream
