"""Feedback schedules: what the live page shows a trainee while a trial records (issue 24 item 5).

A cohort has a default schedule (else ``continuous``, today's page) and the days a retention test
must wait after the last practice trial (7 unless set); a subject may override the cohort's
schedule. When a trial is created (its recording starts) the schedule in force is stored with it
(``trial_feedback``), so a later change never rewrites what a past trial was shown. A retention
test records with feedback off (``none``). The rules are in docs/progression.md, "Feedback
schedules".
"""

from __future__ import annotations

from datetime import timedelta
from typing import Any

from sqlalchemy import or_, select
from sqlalchemy.orm import Session

from forceskill.services.accounts import audit
from forceskill.services.accounts.access import (
    Principal,
    can_see_cohort,
    ensure_can_manage_cohort,
    ensure_can_read_subject,
    missing,
)
from forceskill.services.assessment.feedback import target_band_n
from forceskill.services.catalog.trials import get_trial
from forceskill.services.errors import Conflict, Forbidden, InvalidInput
from forceskill.storage.base import utcnow
from forceskill.storage.models import Cohort, Subject, Trial, TrialStatus, UserRole
from forceskill.storage.models_progression import (
    CohortFeedbackSchedule,
    FeedbackKind,
    ScheduleSource,
    SubjectFeedbackSchedule,
    TrialFeedback,
)

DEFAULT_KIND = FeedbackKind.CONTINUOUS
DEFAULT_RETENTION_DAYS = 7
RETENTION_DAYS_RANGE = (1, 365)
FADE_STEP_FIFTHS = 1
"""Under ``faded`` each completed practice trial takes a fifth off the share (floor 1/5)."""
MAX_INCISIONS = 64
"""The incisions a trial's shown list covers (a trial has at most 12; the list is bounded)."""
WITHHELD_KINDS = frozenset({FeedbackKind.NONE, FeedbackKind.SUMMARY})
"""Schedules under which a trainee's live socket gets no force while the trial records."""


class RetentionTooSoon(Conflict):
    """A retention test asked for before the cohort's days since the last practice trial."""

    code = "retention_too_soon"


def faded_share(completed_practice: int) -> float:
    """The share of incisions with feedback under ``faded``: max(0.2, 1 - 0.2 * completed)."""
    return max(1, 5 - FADE_STEP_FIFTHS * completed_practice) / 5


def shown_incisions(kind: FeedbackKind, share: float | None, n: int = MAX_INCISIONS) -> list[int]:
    """The 1-based incisions given live feedback and a card while the trial records.

    ``continuous`` and ``bandwidth``: all (bandwidth filters by force on the page); ``faded``:
    incision i is shown when ceil(i * share) > ceil((i - 1) * share), which shows the first
    incision, spreads the others evenly and shows exactly ceil(n * share) of the first n (in
    integer fifths, so no rounding moves an incision); ``summary`` and ``none``: none.
    """
    if kind in WITHHELD_KINDS:
        return []
    if kind is not FeedbackKind.FADED or share is None:
        return list(range(1, n + 1))
    fifths = round(share * 5)
    return [i for i in range(1, n + 1) if -(-i * fifths // 5) > -(-(i - 1) * fifths // 5)]


def _cohort_row(session: Session, cohort_id: int) -> CohortFeedbackSchedule | None:
    return session.get(CohortFeedbackSchedule, cohort_id)


def _cohort_read(cohort_id: int, row: CohortFeedbackSchedule | None) -> dict[str, Any]:
    return {
        "cohort_id": cohort_id,
        "kind": row.kind.value if row else DEFAULT_KIND.value,
        "retention_days": row.retention_days if row else DEFAULT_RETENTION_DAYS,
        "set": row is not None,
        "updated_at": row.updated_at if row else None,
    }


def cohort_schedule(session: Session, principal: Principal, cohort_id: int) -> dict[str, Any]:
    """A cohort's default schedule (``continuous`` and 7 days when never set)."""
    if session.get(Cohort, cohort_id) is None or not can_see_cohort(session, principal, cohort_id):
        raise missing("cohort", cohort_id)
    return _cohort_read(cohort_id, _cohort_row(session, cohort_id))


def set_cohort_schedule(
    session: Session,
    principal: Principal,
    cohort_id: int,
    *,
    kind: FeedbackKind,
    retention_days: int,
) -> dict[str, Any]:
    """Set a cohort's default schedule (its admins and instructors only); audited."""
    if session.get(Cohort, cohort_id) is None:
        raise missing("cohort", cohort_id)
    ensure_can_manage_cohort(session, principal, cohort_id)
    low, high = RETENTION_DAYS_RANGE
    if not low <= retention_days <= high:
        raise InvalidInput(f"retention_days must be between {low} and {high}, got {retention_days}")
    row = _cohort_row(session, cohort_id)
    if row is None:
        row = CohortFeedbackSchedule(cohort_id=cohort_id, kind=kind, retention_days=retention_days)
        session.add(row)
    else:
        row.kind, row.retention_days, row.updated_at = kind, retention_days, utcnow()
    session.flush()
    audit.record(
        session,
        principal.user,
        "set_feedback_schedule",
        "cohort",
        cohort_id,
        kind=kind.value,
        retention_days=retention_days,
    )
    return _cohort_read(cohort_id, row)


def _subject(session: Session, principal: Principal, subject_id: int) -> Subject:
    subject = session.get(Subject, subject_id)
    if subject is None:
        raise missing("subject", subject_id)
    ensure_can_read_subject(session, principal, subject)
    return subject


def in_force(session: Session, subject: Subject) -> tuple[FeedbackKind, ScheduleSource, int]:
    """(kind, where it comes from, retention days) for the subject's next trial."""
    cohort = _cohort_row(session, subject.cohort_id)
    days = cohort.retention_days if cohort else DEFAULT_RETENTION_DAYS
    own = session.get(SubjectFeedbackSchedule, subject.id)
    if own is not None:
        return own.kind, ScheduleSource.SUBJECT, days
    if cohort is not None:
        return cohort.kind, ScheduleSource.COHORT, days
    return DEFAULT_KIND, ScheduleSource.DEFAULT, days


def _subject_read(session: Session, subject: Subject) -> dict[str, Any]:
    kind, source, days = in_force(session, subject)
    own = session.get(SubjectFeedbackSchedule, subject.id)
    return {
        "subject_id": subject.id,
        "override": own.kind.value if own else None,
        "kind": kind.value,
        "source": source.value,
        "retention_days": days,
        "next_faded_share": faded_share(_completed_practice(session, subject.id, None)),
    }


def subject_schedule(session: Session, principal: Principal, subject_id: int) -> dict[str, Any]:
    """The subject's override (or None), the schedule in force and where it comes from."""
    return _subject_read(session, _subject(session, principal, subject_id))


def set_subject_schedule(
    session: Session, principal: Principal, subject_id: int, *, kind: FeedbackKind | None
) -> dict[str, Any]:
    """Set (or with None clear) a subject's override; instructors of its cohort and admins."""
    subject = _subject(session, principal, subject_id)
    if principal.role is UserRole.TRAINEE:
        raise Forbidden("trainee accounts may not set feedback schedules")
    own = session.get(SubjectFeedbackSchedule, subject.id)
    if kind is None and own is not None:
        session.delete(own)
    elif kind is not None and own is None:
        session.add(SubjectFeedbackSchedule(subject_id=subject.id, kind=kind))
    elif kind is not None and own is not None:
        own.kind, own.updated_at = kind, utcnow()
    session.flush()
    audit.record(
        session,
        principal.user,
        "set_feedback_schedule",
        "subject",
        subject.id,
        kind=kind.value if kind else None,
    )
    return _subject_read(session, subject)


def _practice_trials(session: Session, subject_id: int, before_id: int | None) -> list[Trial]:
    """The subject's completed trials that are not retention tests (oldest first)."""
    stmt = (
        select(Trial)
        .outerjoin(TrialFeedback, TrialFeedback.trial_id == Trial.id)
        .where(
            Trial.subject_id == subject_id,
            Trial.status.in_((TrialStatus.COMPLETE, TrialStatus.FITTED)),
            or_(TrialFeedback.trial_id.is_(None), TrialFeedback.retention_test.is_(False)),
        )
        .order_by(Trial.created_at, Trial.id)
    )
    if before_id is not None:
        stmt = stmt.where(Trial.id < before_id)
    return list(session.scalars(stmt))


def _completed_practice(session: Session, subject_id: int, before_id: int | None) -> int:
    return len(_practice_trials(session, subject_id, before_id))


def _check_retention(session: Session, trial: Trial, days: int) -> None:
    """Refuse a retention test with no practice yet, or sooner than ``days`` after the last."""
    practice = _practice_trials(session, trial.subject_id, trial.id)
    if not practice:
        raise RetentionTooSoon(
            "a retention test needs a completed practice trial before it; this subject has none"
        )
    last = practice[-1]
    due = last.created_at + timedelta(days=days)
    now = utcnow()
    if now < due:
        raise RetentionTooSoon(
            f"a retention test needs at least {days} days after the last practice trial "
            f"({last.label}, recorded {last.created_at:%Y-%m-%d %H:%M} UTC); it is due from "
            f"{due:%Y-%m-%d %H:%M} UTC",
            details={
                "last_practice_trial_id": last.id,
                "last_practice_at": last.created_at.isoformat(),
                "retention_days": days,
                "due_at": due.isoformat(),
            },
        )


def bandwidth_band(reference_force_n: float, alarm_n: float | None) -> tuple[float, float]:
    """(low, high) N of ``bandwidth``: high is the instructor's force alarm when set, else the
    surgeons' 90th percentile of peak force; low the surgeons' 10th percentile, or high if lower
    (``services.assessment.feedback.target_band_n``)."""
    band = target_band_n(reference_force_n)
    high = alarm_n if alarm_n is not None else band["high"]
    return min(band["low"], high), high


def stamp_trial(
    session: Session, principal: Principal, trial: Trial, *, retention_test: bool
) -> TrialFeedback:
    """Store the schedule in force with a trial just created (its recording start); audited.

    A retention test is refused (409 ``retention_too_soon``, with the reason) before the
    cohort's days since the last practice trial, and records under ``none``.
    """
    kind, source, days = in_force(session, trial.subject)
    if retention_test:
        _check_retention(session, trial, days)
        kind, source = FeedbackKind.NONE, ScheduleSource.RETENTION
    share = (
        faded_share(_completed_practice(session, trial.subject_id, trial.id))
        if kind is FeedbackKind.FADED
        else None
    )
    low, high = (
        bandwidth_band(trial.reference_force_n, trial.subject.force_alarm_n)
        if kind is FeedbackKind.BANDWIDTH
        else (None, None)
    )
    row = TrialFeedback(
        trial_id=trial.id,
        kind=kind,
        source=source,
        faded_share=share,
        band_low_n=low,
        band_high_n=high,
        retention_test=retention_test,
    )
    session.add(row)
    session.flush()
    audit.record(
        session,
        principal.user,
        "stamp_feedback_schedule",
        "trial",
        trial.id,
        kind=kind.value,
        source=source.value,
        faded_share=share,
        retention_test=retention_test,
    )
    return row


def trial_read(session: Session, trial: Trial) -> dict[str, Any]:
    """A trial's stored schedule; trials from before schedules read as ``continuous``."""
    row = session.get(TrialFeedback, trial.id)
    kind = row.kind if row else FeedbackKind.CONTINUOUS
    share = row.faded_share if row else None
    return {
        "trial_id": trial.id,
        "kind": kind.value,
        "source": row.source.value if row else None,
        "recorded": row is not None,
        "faded_share": share,
        "band_n": (
            {"low": row.band_low_n, "high": row.band_high_n}
            if row is not None and row.band_high_n is not None
            else None
        ),
        "retention_test": row.retention_test if row else False,
        "shown_incisions": shown_incisions(kind, share),
    }


def trial_schedule(session: Session, principal: Principal, trial_id: int) -> dict[str, Any]:
    """The schedule a trial the caller may read was recorded under."""
    return trial_read(session, get_trial(session, principal, trial_id))


def live_feedback(session: Session, principal: Principal, trial: Trial) -> dict[str, Any]:
    """The ``feedback`` of a live socket's hello: the trial's stored schedule (with its band
    under ``bandwidth``) and whether this socket's force is withheld (a trainee's, under
    ``none`` or ``summary``)."""
    read = trial_read(session, trial)
    return {**read, "withheld": withholds(principal, FeedbackKind(read["kind"]))}


def withholds(principal: Principal, kind: FeedbackKind) -> bool:
    """Whether a live socket gets no force: trainees under ``none`` and ``summary`` (an
    instructor or admin watching still sees it)."""
    return principal.role is UserRole.TRAINEE and kind in WITHHELD_KINDS
