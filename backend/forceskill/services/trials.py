"""Trials and their incisions: create, list with filters, upload profiles, update."""

from __future__ import annotations

from datetime import date

from sqlalchemy import select
from sqlalchemy.orm import Session

from forceskill.analysis import segmentation
from forceskill.services import audit
from forceskill.services.access import (
    Principal,
    ensure_can_read_subject,
    ensure_can_write_subject,
    subject_visibility,
)
from forceskill.services.errors import Conflict, InvalidInput, NotFound
from forceskill.services.profiles import UploadedProfiles
from forceskill.storage.models import (
    Calibration,
    Incision,
    Instrument,
    Side,
    Subject,
    Trial,
    TrialStatus,
)
from forceskill.storage.queries import Page, paginate


def side_of(index: int) -> Side:
    """The stored side of 1-based incision `index` (the segmentation's convention)."""
    return Side(segmentation.side_of(index))


excision_of = segmentation.excision_of


def list_trials(
    session: Session,
    principal: Principal,
    *,
    subject_id: int | None = None,
    cohort_id: int | None = None,
    status: TrialStatus | None = None,
    date_from: date | None = None,
    date_to: date | None = None,
    page: int = 1,
    page_size: int = 50,
) -> Page[Trial]:
    stmt = (
        select(Trial)
        .join(Subject)
        .where(subject_visibility(principal))
        .order_by(Trial.performed_on.is_(None), Trial.performed_on, Trial.id)
    )
    if subject_id is not None:
        stmt = stmt.where(Trial.subject_id == subject_id)
    if cohort_id is not None:
        stmt = stmt.where(Subject.cohort_id == cohort_id)
    if status is not None:
        stmt = stmt.where(Trial.status == status)
    if date_from is not None:
        stmt = stmt.where(Trial.performed_on >= date_from)
    if date_to is not None:
        stmt = stmt.where(Trial.performed_on <= date_to)
    return paginate(session, stmt, page, page_size)


def get_trial(session: Session, principal: Principal, trial_id: int) -> Trial:
    trial = session.get(Trial, trial_id)
    if trial is None:
        raise NotFound(f"no trial with id {trial_id}")
    ensure_can_read_subject(session, principal, trial.subject)
    return trial


def _latest_calibration(session: Session, instrument_id: int) -> Calibration | None:
    return session.scalar(
        select(Calibration)
        .where(Calibration.instrument_id == instrument_id)
        .order_by(Calibration.id.desc())
    )


def create_trial(
    session: Session,
    principal: Principal,
    *,
    subject_id: int,
    reference_force_n: float,
    sample_rate_hz: float,
    attempt: int | None = None,
    label: str | None = None,
    performed_on: date | None = None,
    instrument_id: int | None = None,
    notes: str = "",
) -> Trial:
    """A new trial in status `recording`; it records the instrument's latest calibration."""
    subject = session.get(Subject, subject_id)
    if subject is None:
        raise NotFound(f"no subject with id {subject_id}")
    ensure_can_write_subject(session, principal, subject)
    if attempt is None:
        attempts = [t.attempt for t in subject.trials]
        attempt = max(attempts, default=0) + 1
    elif any(t.attempt == attempt for t in subject.trials):
        raise Conflict(f"subject {subject.code} already has attempt {attempt}")
    label = label or f"{subject.code}-{attempt}"
    if session.scalar(select(Trial.id).where(Trial.label == label)) is not None:
        raise Conflict(f"a trial labelled {label!r} already exists")
    calibration = None
    if instrument_id is not None:
        if session.get(Instrument, instrument_id) is None:
            raise NotFound(f"no instrument with id {instrument_id}")
        calibration = _latest_calibration(session, instrument_id)
    trial = Trial(
        label=label,
        subject_id=subject.id,
        attempt=attempt,
        performed_on=performed_on or date.today(),
        instrument_id=instrument_id,
        calibration_id=calibration.id if calibration else None,
        status=TrialStatus.RECORDING,
        sample_rate_hz=sample_rate_hz,
        reference_force_n=reference_force_n,
        calibrated=True,
        notes=notes,
    )
    session.add(trial)
    session.flush()
    audit.record(session, principal.user, "create", "trial", trial.id, label=label)
    return trial


def update_trial(
    session: Session, principal: Principal, trial_id: int, *, changes: dict[str, object]
) -> Trial:
    """Change descriptive fields (performed_on, notes, instrument_id)."""
    trial = get_trial(session, principal, trial_id)
    ensure_can_write_subject(session, principal, trial.subject)
    instrument_id = changes.get("instrument_id")
    if isinstance(instrument_id, int) and session.get(Instrument, instrument_id) is None:
        raise NotFound(f"no instrument with id {instrument_id}")
    for field, value in changes.items():
        setattr(trial, field, value)
    session.flush()
    audit.record(session, principal.user, "update", "trial", trial.id, fields=sorted(changes))
    return trial


def replace_incisions(
    session: Session,
    principal: Principal,
    trial_id: int,
    upload: UploadedProfiles,
    *,
    sample_rate_hz: float | None = None,
) -> Trial:
    """Store a trial's complete set of profiles (replacing any), in newtons and normalised."""
    trial = get_trial(session, principal, trial_id)
    ensure_can_write_subject(session, principal, trial.subject)
    if upload.unit == "newton" and not trial.calibrated:
        raise InvalidInput("this trial holds normalised forces only; upload with unit=normalised")
    rate = sample_rate_hz or trial.sample_rate_hz
    trial.incisions.clear()
    session.flush()
    for index, profile in enumerate(upload.profiles, start=1):
        if upload.unit == "newton":
            force_n: list[float] | None = profile
            normalised = [f / trial.reference_force_n for f in profile]
        else:
            force_n, normalised = None, profile
        trial.incisions.append(
            Incision(
                index=index,
                excision_number=excision_of(index),
                side=side_of(index),
                sample_rate_hz=rate,
                force_n=force_n,
                force_normalised=normalised,
            )
        )
    if upload.unit == "normalised":
        trial.calibrated = False
    trial.status = TrialStatus.COMPLETE
    session.flush()
    audit.record(
        session, principal.user, "upload", "trial", trial.id, incisions=len(upload.profiles)
    )
    return trial


def get_incision(session: Session, principal: Principal, incision_id: int) -> Incision:
    incision = session.get(Incision, incision_id)
    if incision is None:
        raise NotFound(f"no incision with id {incision_id}")
    ensure_can_read_subject(session, principal, incision.trial.subject)
    return incision
