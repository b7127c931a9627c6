"""The events that make statements, called inside the transaction that stores the event, so a
statement exists exactly when its event does (rolled back together).

Emitted for learners of this site (never for the published reference cohort, whose subjects
are not): a trial completed (its analysis stored for the first time since its incisions were
set: live or uploaded; a retention trial as a retention test) and a rating given or its score
changed; a trainee reached proficiency or relapsed (a stored progression event,
``services.progression.events``).
"""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from forceskill.services.xapi import outbox, profile
from forceskill.storage.models import Rating, ReferenceModel, Subject, Trial
from forceskill.storage.models_criteria import ProgressionCriterion, ProgressionEvent
from forceskill.storage.models_progression import FeedbackKind, TrialFeedback


def _retention_and_feedback(session: Session, trial: Trial) -> tuple[bool, str]:
    feedback = session.get(TrialFeedback, trial.id)
    if feedback is None:  # recorded before schedules existed: shown continuous feedback
        return False, FeedbackKind.CONTINUOUS.value
    return feedback.retention_test, feedback.kind.value


def trial_completed(
    session: Session, trial: Trial, analysis: dict[str, Any], reference_row: ReferenceModel
) -> None:
    """A trial's analysis was stored: ``completed`` with its features and predicted scores as
    the reference's evidence allows them (a score only where it calls the target reliable)."""
    subject = trial.subject
    if subject.cohort.is_reference:
        return
    retention, feedback = _retention_and_feedback(session, trial)
    # imported here: evidence_answers reads fits through the module that calls this one
    from forceskill.services.assessment.evidence_answers import trial_answers

    def predictions() -> dict[str, Any]:  # only built when xAPI is on (the builder runs)
        return trial_answers(session, reference_row, analysis["parameters"])["targets"]

    outbox.add(
        session,
        "completed",
        subject.id,
        lambda statement_id, at, site: profile.completed(
            statement_id,
            at,
            site,
            subject_code=subject.code,
            cohort=(subject.cohort.id, subject.cohort.name),
            trial=(trial.id, trial.label, trial.attempt),
            retention=retention,
            feedback=feedback,
            reference_version=reference_row.version,
            n_incisions=len(trial.incisions),
            features=analysis["features"],
            predictions=predictions(),
        ),
    )


def trial_rated(session: Session, rating: Rating) -> None:
    """An expert gave or changed a rating: ``scored`` with the score on its scale."""
    trial, expert = rating.trial, rating.expert
    subject = trial.subject
    if subject.cohort.is_reference:
        return
    retention, _ = _retention_and_feedback(session, trial)
    raw = None
    if rating.raw_score is not None and rating.raw_scale_max is not None:
        raw = (rating.raw_score, rating.raw_scale_max)
    outbox.add(
        session,
        "scored",
        subject.id,
        lambda statement_id, at, site: profile.scored(
            statement_id,
            at,
            site,
            subject_code=subject.code,
            cohort=(subject.cohort.id, subject.cohort.name),
            trial=(trial.id, trial.label, retention),
            expert=(expert.code, expert.name),
            rating_id=rating.id,
            score=rating.score,
            scale=(rating.scale_min, rating.scale_max),
            raw=raw,
        ),
    )


def _criterion(criterion: ProgressionCriterion) -> dict[str, Any]:
    """The criterion version an event was recorded under, as the statements carry it."""
    return {
        "id": criterion.id,
        "version": criterion.version,
        "streak": criterion.streak,
        "acceptable": criterion.acceptable,
        "unacceptable": criterion.unacceptable,
    }


def progression_event(
    session: Session,
    subject: Subject,
    trial: Trial,
    event: ProgressionEvent,
    criterion: ProgressionCriterion,
    cusum: tuple[float, float] | None = None,
) -> None:
    """A stored progression event: ``mastered`` (proficiency reached at ``trial``) or, with the
    CUSUM's (score, limit) where it signalled, ``relapsed``."""
    if subject.cohort.is_reference:
        return
    verb = "mastered" if cusum is None else "relapsed"
    outbox.add(
        session,
        verb,
        subject.id,
        lambda statement_id, at, site: profile.progression(
            statement_id,
            at,
            site,
            subject_code=subject.code,
            cohort=(subject.cohort.id, subject.cohort.name),
            trial=(trial.id, trial.label),
            number=event.number,
            criterion=_criterion(criterion),
            event_id=event.id,
            cusum=cusum,
        ),
    )
