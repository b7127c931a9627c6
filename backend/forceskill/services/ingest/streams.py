"""What every ingest path shares: who may record, the stream row, its calibration, its status.

A stream (``ingest_stream``) is one continuous recording into one trial, from a serial port the
server reads or from a bridge. Its calibration is chosen when it starts, from the device that is
actually connected (:mod:`forceskill.services.ingest.devices`), and stored with it.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.services.accounts import audit
from forceskill.services.accounts.access import (
    Principal,
    can_read_subject,
    missing,
    subject_visibility,
)
from forceskill.services.errors import Conflict, NotFound
from forceskill.services.ingest.devices import DeviceCalibration
from forceskill.services.ingest.pipeline import PipelineSettings
from forceskill.storage.models import Subject, Trial, TrialStatus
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


def ensure_can_ingest(
    session: Session, principal: Principal, trial: Trial, *, as_missing: NotFound | None = None
) -> None:
    """The ``ingest`` scope and a subject the caller may see (trainees: their own); a trial the
    caller may not see answers as a missing one (404 `as_missing`, by default the trial's)."""
    principal.require_scope("ingest")
    if not can_read_subject(session, principal, trial.subject):
        raise as_missing or missing("trial", trial.id)


def ensure_still_visible(
    session: Session, principal: Principal, trial_ids: Collection[int], scope: str
) -> None:
    """An open socket's right to its trials, re-decided at each of its re-checks: ``scope``,
    and every trial visible to the caller as they stand now (role, a cohort's instructors, the
    subject's account and cohort, the trial's subject), by the subject-visibility rule HTTP
    uses; one query (the trials and their subjects by primary key), cheap enough twice a
    second per socket.

    Raises
    ------
    InsufficientScope, NotFound
        403 without the scope; 404 as a missing trial (no names) for the first trial the
        caller may no longer see.
    """
    principal.require_scope(scope)
    wanted = sorted(trial_ids)
    if not wanted:
        return
    visible = set(
        session.scalars(
            select(Trial.id)
            .join(Subject, Trial.subject_id == Subject.id)
            .where(Trial.id.in_(wanted), subject_visibility(principal))
        )
    )
    for trial_id in wanted:
        if trial_id not in visible:
            raise missing("trial", trial_id)


def trial_for_ingest(session: Session, principal: Principal, trial_id: int) -> Trial:
    """A recording trial the caller may record into."""
    trial = session.get(Trial, trial_id)
    if trial is None:
        raise missing("trial", trial_id)
    ensure_can_ingest(session, principal, trial)
    if trial.status is not TrialStatus.RECORDING:
        raise Conflict(f"trial {trial.label} is {trial.status.value}; start a new trial to record")
    return trial


def stream_for(session: Session, principal: Principal, stream_pk: int) -> IngestStream:
    """A stream of a trial the caller may record into; any other reads as a missing stream,
    never naming its trial."""
    stream = session.get(IngestStream, stream_pk)
    if stream is None:
        raise missing("ingest session", stream_pk)
    ensure_can_ingest(
        session, principal, stream.trial, as_missing=missing("ingest session", stream_pk)
    )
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
