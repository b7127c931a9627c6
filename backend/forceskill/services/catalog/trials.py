"""Trials and their incisions: create, list with filters, upload profiles, update, discard.

A trial is *abandoned* when it is still `recording`, holds no incision, has had at least one
ingest session and none is running (the port was silent, the session stopped or failed). An
abandoned trial does not keep its attempt number: creating the subject's next trial (without an
explicit attempt) discards it first, audited, and the new trial takes the lowest attempt number
no remaining trial of the subject holds. A recording trial that never had a session is waiting
for an upload or a recording and is kept.
"""

from __future__ import annotations

from datetime import date

from sqlalchemy import delete, exists, func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from forceskill.analysis import segmentation
from forceskill.services.accounts import audit
from forceskill.services.accounts.access import (
    Principal,
    ensure_can_read_subject,
    ensure_can_write_subject,
    missing,
    subject_visibility,
)
from forceskill.services.catalog.profiles import UploadedProfiles
from forceskill.services.errors import Conflict, InvalidInput, NotFound
from forceskill.services.pages import keyset_page
from forceskill.services.validation import check_rate, check_reference_force
from forceskill.storage.models import (
    Calibration,
    Incision,
    Instrument,
    ModelFit,
    Side,
    Subject,
    Trial,
    TrialStatus,
)
from forceskill.storage.models_ingest import IngestState, IngestStream
from forceskill.storage.queries import Page

UNDATED = date(9999, 12, 31)  # sorts undated trials after every dated one


def side_of(index: int) -> Side:
    """The stored side of 1-based incision `index` (the segmentation's convention)."""
    return Side(segmentation.side_of(index))


excision_of = segmentation.excision_of


def label_taken(label: str) -> Conflict:
    """The answer for a label another trial of the same subject holds: labels are unique per
    subject only, so the clash is with a trial the caller may see; it names no id."""
    return Conflict(f"this subject already has a trial labelled {label!r}")


def subject_has_label(session: Session, subject_id: int, label: str) -> bool:
    """Whether a trial of the subject already holds `label` (other subjects' labels are free)."""
    held = select(Trial.id).where(Trial.subject_id == subject_id, Trial.label == label)
    return session.scalar(held) is not None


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
    after: str | None = None,
) -> Page[Trial]:
    """The visible trials by date (undated last) then id: numbered pages, or keyset pages
    continuing `after` a previous page's ``next_after``."""
    stmt = select(Trial).join(Subject).where(subject_visibility(principal))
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
    keys = (func.coalesce(Trial.performed_on, UNDATED), Trial.id)
    return keyset_page(session, stmt, keys, page=page, page_size=page_size, after=after)


def get_trial(session: Session, principal: Principal, trial_id: int) -> Trial:
    trial = session.get(Trial, trial_id)
    if trial is None:
        raise missing("trial", trial_id)
    ensure_can_read_subject(
        session, principal, trial.subject, as_missing=missing("trial", trial_id)
    )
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
        raise missing("subject", subject_id)
    ensure_can_write_subject(session, principal, subject)
    sample_rate_hz = check_rate("sample_rate_hz", sample_rate_hz)
    reference_force_n = check_reference_force("reference_force_n", reference_force_n)
    if attempt is None:
        for abandoned in [t for t in subject.trials if is_abandoned(session, t)]:
            _remove(session, principal, abandoned, reason="abandoned")
        attempt = lowest_free_attempt({t.attempt for t in subject.trials})
    elif any(t.attempt == attempt for t in subject.trials):
        raise Conflict(f"subject {subject.code} already has attempt {attempt}")
    label = label or f"{subject.code}-{attempt}"
    if subject_has_label(session, subject.id, label):
        raise label_taken(label)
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
    try:
        session.flush()
    except IntegrityError:  # a concurrent create took this attempt or label first
        raise Conflict(
            "another trial of this subject was created at the same moment; retry"
        ) from None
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
    """Store a trial's complete set of profiles (replacing any, and dropping the fits of the
    ones replaced), in newtons and normalised."""
    trial = get_trial(session, principal, trial_id)
    ensure_can_write_subject(session, principal, trial.subject)
    if upload.unit == "newton" and not trial.calibrated:
        raise InvalidInput("this trial holds normalised forces only; upload with unit=normalised")
    rate = check_rate("sample_rate_hz", sample_rate_hz or trial.sample_rate_hz)
    trial.incisions.clear()
    # the fits (and their features, by cascade) were of the replaced incisions
    session.execute(delete(ModelFit).where(ModelFit.trial_id == trial.id))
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
        raise missing("incision", incision_id)
    ensure_can_read_subject(
        session, principal, incision.trial.subject, as_missing=missing("incision", incision_id)
    )
    return incision


def lowest_free_attempt(taken: set[int]) -> int:
    """The smallest attempt number (from 1) not in `taken`."""
    return next(n for n in range(1, len(taken) + 2) if n not in taken)


def _has_incisions(session: Session, trial: Trial) -> bool:
    return session.scalar(select(exists().where(Incision.trial_id == trial.id))) or False


def _streams(session: Session, trial: Trial) -> list[IngestState]:
    return list(
        session.scalars(select(IngestStream.state).where(IngestStream.trial_id == trial.id))
    )


def is_abandoned(session: Session, trial: Trial) -> bool:
    """Recording, no incision, and every one of its (at least one) ingest sessions ended."""
    if trial.status is not TrialStatus.RECORDING or _has_incisions(session, trial):
        return False
    states = _streams(session, trial)
    return bool(states) and IngestState.RUNNING not in states


def _remove(
    session: Session, principal: Principal, trial: Trial, *, reason: str, **details: int
) -> None:
    """Delete the trial (its streams and chunks cascade in the database), audited."""
    audit.record(
        session,
        principal.user,
        "discard",
        "trial",
        trial.id,
        label=trial.label,
        attempt=trial.attempt,
        subject_id=trial.subject_id,
        reason=reason,
        **details,
    )
    subject = trial.subject
    session.execute(delete(Trial).where(Trial.id == trial.id))
    session.expunge(trial)
    session.expire(subject, ["trials"])


def discard_recorded_trial(
    session: Session, principal: Principal, trial: Trial, *, samples: int
) -> None:
    """Remove a `recording` trial with what it recorded (streams, samples, incisions), once
    its ingest sessions have ended (the ingest use case stops them and checks the caller)."""
    ensure_can_write_subject(session, principal, trial.subject)
    if IngestState.RUNNING in _streams(session, trial):
        raise Conflict("an ingest session is recording into this trial; stop it first")
    incisions = session.scalar(select(func.count()).where(Incision.trial_id == trial.id))
    details = {"incisions": incisions or 0, "samples": samples}
    _remove(session, principal, trial, reason="discarded_recording", **details)


def discard_trial(session: Session, principal: Principal, trial_id: int) -> None:
    """Remove an empty `recording` trial: its trainee or an instructor/admin who may see it.

    Refused (409) once it holds incisions, when it is no longer recording, or while an ingest
    session is running into it (stop that first).
    """
    trial = get_trial(session, principal, trial_id)
    ensure_can_write_subject(session, principal, trial.subject)
    if trial.status is not TrialStatus.RECORDING:
        raise Conflict(f"this trial is {trial.status.value}; only a recording trial is discarded")
    if _has_incisions(session, trial):
        raise Conflict("this trial holds incisions; it cannot be discarded")
    if IngestState.RUNNING in _streams(session, trial):
        raise Conflict("an ingest session is recording into this trial; stop it first")
    _remove(session, principal, trial, reason="discarded")
