"""Each trainee's progression and the cohort's, from their stored outcomes (issue 24 items 3, 5).

The outcomes are read as stored (each judged by the criterion version in force when its trial's
fit was stored); the sequential tests use the settings of the cohort's criterion in force now.
Retention tests are kept out of the practice sequence and compared with its end instead.
Reaching proficiency and relapsing are also stored as events when they happen (``events``):
the reports list them, and a relapse alert names its stored event.
Reads only: nothing here writes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from statistics import median
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from forceskill.analysis import cusum
from forceskill.analysis import progression as analysis
from forceskill.analysis.assessment import CONSENSUS
from forceskill.analysis.learning_curve import CurveError, fit_learning_curve
from forceskill.services.accounts.access import (
    Principal,
    can_see_cohort,
    ensure_can_read_subject,
    missing,
    subject_visibility,
)
from forceskill.services.assessment.stored import FitNeeded, stored_analyses, stored_reference
from forceskill.services.progression import criteria, goals
from forceskill.storage.models import Cohort, Subject, SubjectRole, Trial, UserRole
from forceskill.storage.models_criteria import ProgressionCriterion, ProgressionEvent, TrialOutcome
from forceskill.storage.models_progression import FeedbackKind, TrialFeedback

END_OF_PRACTICE = 3
"""Practice trials before a retention test that stand for the end of practice."""


@dataclass(frozen=True)
class TrialRow:
    """One trial with its stored schedule and its newest outcome (either may be missing)."""

    trial: Trial
    outcome: TrialOutcome | None
    feedback: TrialFeedback | None
    version: int | None

    @property
    def retention(self) -> bool:
        """Whether the trial was recorded as a retention test."""
        return bool(self.feedback and self.feedback.retention_test)


def judged_pairs(rows: Sequence[TrialRow]) -> list[tuple[TrialRow, TrialOutcome]]:
    """The judged practice trials (an outcome, not a retention test), with their outcomes."""
    return [(r, r.outcome) for r in rows if r.outcome is not None and not r.retention]


def trial_rows(session: Session, subject_ids: Sequence[int]) -> dict[int, list[TrialRow]]:
    """Subject id -> its trials (oldest first) with schedule and newest outcome, in one query."""
    newest = (
        select(TrialOutcome.trial_id, func.max(TrialOutcome.id).label("outcome_id"))
        .group_by(TrialOutcome.trial_id)
        .subquery()
    )
    stmt = (
        select(Trial, TrialOutcome, TrialFeedback, ProgressionCriterion.version)
        .outerjoin(newest, newest.c.trial_id == Trial.id)
        .outerjoin(TrialOutcome, TrialOutcome.id == newest.c.outcome_id)
        .outerjoin(ProgressionCriterion, ProgressionCriterion.id == TrialOutcome.criterion_id)
        .outerjoin(TrialFeedback, TrialFeedback.trial_id == Trial.id)
        .where(Trial.subject_id.in_(subject_ids))
        .order_by(Trial.created_at, Trial.id)
    )
    grouped: dict[int, list[TrialRow]] = {i: [] for i in subject_ids}
    for trial, outcome, feedback, version in session.execute(stmt):
        grouped[trial.subject_id].append(TrialRow(trial, outcome, feedback, version))
    return grouped


def stored_events(session: Session, subject_ids: Sequence[int]) -> dict[int, list[dict[str, Any]]]:
    """Subject id -> its stored events, oldest first, each with the version it was recorded
    under (one query)."""
    query = (
        select(ProgressionEvent, ProgressionCriterion.version)
        .join(ProgressionCriterion, ProgressionCriterion.id == ProgressionEvent.criterion_id)
        .where(ProgressionEvent.subject_id.in_(subject_ids))
        .order_by(ProgressionEvent.id)
    )
    found: dict[int, list[dict[str, Any]]] = {i: [] for i in subject_ids}
    for event, version in session.execute(query):
        found[event.subject_id].append(
            {
                "id": event.id,
                "kind": event.kind,
                "trial_id": event.trial_id,
                "number": event.number,
                "criterion_id": event.criterion_id,
                "criterion_version": version,
                "cause": event.cause,
                "recorded_at": event.created_at,
            }
        )
    return found


def _trial_read(row: TrialRow) -> dict[str, Any]:
    outcome = row.outcome
    return {
        "trial_id": row.trial.id,
        "label": row.trial.label,
        "attempt": row.trial.attempt,
        "created_at": row.trial.created_at,
        "schedule": (row.feedback.kind if row.feedback else FeedbackKind.CONTINUOUS).value,
        "retention_test": row.retention,
        "outcome": None
        if outcome is None
        else {
            "success": outcome.success,
            "score": outcome.score,
            "score_low": outcome.score_low,
            "criterion_id": outcome.criterion_id,
            "criterion_version": row.version,
            "detail": outcome.detail,
        },
    }


def _at(judged: list[TrialRow], index: int | None) -> dict[str, Any] | None:
    """A 1-based position in the judged sequence as {number, trial_id, label}."""
    if index is None:
        return None
    trial = judged[index - 1].trial
    return {"number": index, "trial_id": trial.id, "label": trial.label}


def _chart(score: np.ndarray, limit: float, signal: dict[str, Any] | None) -> dict[str, Any]:
    return {"score": [float(v) for v in score], "limit": limit, "signal": signal}


def _curve(scores: list[float]) -> dict[str, Any]:
    """The exponential curve of the predicted scores with its intervals, or why there is none."""
    try:
        fit = fit_learning_curve(scores, "exponential")
    except CurveError as exc:
        return {"fitted": False, "reason": str(exc)}
    return {
        "fitted": True,
        "family": fit.family,
        "plateau": fit.plateau,
        "plateau_interval": [fit.plateau_interval.low, fit.plateau_interval.high],
        "trials_to_plateau": fit.trials_to_plateau,
        "trials_to_plateau_interval": [
            fit.trials_to_plateau_interval.low,
            fit.trials_to_plateau_interval.high,
        ],
        "curve": [float(v) for v in fit.fitted],
    }


def _gaussian(
    criterion: ProgressionCriterion, scores: list[float], judged: list[TrialRow]
) -> dict[str, Any] | None:
    """The Gaussian CUSUM of a drop in the predicted score, when the criterion sets one."""
    if criterion.gaussian is None or not scores:
        return None
    g, limit = criterion.gaussian, criterion.limits["gaussian"]["limit"]
    chart = cusum.gaussian_cusum(scores, g["target"], g["sd"], g["shift"], limit, direction="down")
    return _chart(chart.score, limit, _at(judged, chart.signal)) | {"settings": g}


def _retention(rows: list[TrialRow]) -> list[dict[str, Any]]:
    """Each retention test against the last practice trials before it (their scores, successes)."""
    compared = []
    for i, row in enumerate(rows):
        if not row.retention:
            continue
        before = judged_pairs(rows[:i])[-END_OF_PRACTICE:]
        scores = [o.score for _, o in before if o.score is not None]
        end = sum(scores) / len(scores) if scores else None
        test = row.outcome
        score = test.score if test else None
        last = before[-1][0].trial.created_at if before else None
        compared.append(
            {
                "trial_id": row.trial.id,
                "label": row.trial.label,
                "score": score,
                "success": test.success if test else None,
                "end_of_practice": {
                    "trial_ids": [r.trial.id for r, _ in before],
                    "mean_score": end,
                    "successes": sum(o.success for _, o in before),
                    "n": len(before),
                },
                "difference": None if score is None or end is None else score - end,
                "days_after": None
                if last is None
                else (row.trial.created_at - last).total_seconds() / 86400,
            }
        )
    return compared


def _alerts(
    code: str, p: analysis.Progression, judged: list[TrialRow], recorded: dict[str, dict[str, Any]]
) -> list[dict[str, Any]]:
    """The instructor's alerts: a relapse after proficiency, a deterioration before it, stuck.
    A relapse names its stored event under the version in force (``recorded``: kind -> event)
    and when it was recorded."""
    found = []
    if p.relapse_at is not None:
        found.append(("relapse", p.relapse_at, "relapsed after proficiency: the CUSUM signalled"))
    if p.deterioration_at is not None and p.proficient_at is None:
        found.append(("deterioration", p.deterioration_at, "failure rate signalled unacceptable"))
    if p.stuck:
        found.append(("stuck", len(judged), "is stuck: no new best predicted score lately"))
    alerts = []
    for kind, index, what in found:
        at = _at(judged, index)
        assert at is not None
        alert = {"kind": kind, "at": at, "message": f"{code} {what} (trial {at['label']})"}
        if kind == "relapse":
            event = recorded.get("relapse")
            alert |= {
                "event_id": None if event is None else event["id"],
                "recorded_at": None if event is None else event["recorded_at"],
            }
        alerts.append(alert)
    return alerts


def _scores(pairs: list[tuple[TrialRow, TrialOutcome]]) -> list[float]:
    """The predicted scores of the judged trials, or none unless every one has a finite one."""
    scores = [o.score for _, o in pairs if o.score is not None]
    return scores if len(scores) == len(pairs) and all(map(math.isfinite, scores)) else []


def sequence_tests(
    pairs: list[tuple[TrialRow, TrialOutcome]], criterion: ProgressionCriterion
) -> analysis.Progression:
    """The sequential tests of judged practice trials (oldest first) under a criterion's
    settings; used by the reports and by the recording of progression events alike."""
    limits = criterion.limits
    return analysis.progression(
        [0 if o.success else 1 for _, o in pairs],
        _scores(pairs),
        streak=criterion.streak,
        p0=criterion.acceptable,
        p1=criterion.unacceptable,
        cusum_limit=limits["cusum"]["limit"],
        lc_limit=limits["lc_cusum"]["limit"],
        window=criterion.stuck_window,
    )


def summarise(
    subject: Subject,
    rows: list[TrialRow],
    criterion: ProgressionCriterion | None,
    stored: list[dict[str, Any]],
) -> dict[str, Any]:
    """One subject's progression from their rows under the criterion's test settings, with
    their stored progression events (``stored``, every version's)."""
    pairs = judged_pairs(rows)
    judged = [r for r, _ in pairs]
    base: dict[str, Any] = {
        "subject_id": subject.id,
        "code": subject.code,
        "judged": len(judged),
        "trials": [_trial_read(r) for r in rows],
        "retention": _retention(rows),
        "criterion": None if criterion is None else criteria.criterion_read(criterion),
        "events": stored,
        "tests": None,
    }
    if criterion is None or not judged:
        return base
    scores = _scores(pairs)
    limits = criterion.limits
    p = sequence_tests(pairs, criterion)
    base["tests"] = {
        "proficient": p.proficient_at is not None,
        "proficient_at": _at(judged, p.proficient_at),
        "competence_at": _at(judged, p.competence_at),
        "deterioration_at": _at(judged, p.deterioration_at),
        "relapse_at": _at(judged, p.relapse_at),
        "stuck": p.stuck,
        "cusum": _chart(
            p.cusum_score, limits["cusum"]["limit"], _at(judged, p.relapse_at or p.deterioration_at)
        ),
        "lc_cusum": _chart(p.lc_score, limits["lc_cusum"]["limit"], _at(judged, p.competence_at)),
        "gaussian": _gaussian(criterion, scores, judged),
        "curve": _curve(scores) if scores else {"fitted": False, "reason": "no predicted scores"},
        "sequence": [r.trial.id for r in judged],
        "alerts": _alerts(
            subject.code,
            p,
            judged,
            {e["kind"]: e for e in stored if e["criterion_id"] == criterion.id},
        ),
    }
    return base


def experts_level(session: Session) -> dict[str, Any] | None:
    """The mean predicted consensus score of the site's surgeons' trials, with their number."""
    try:
        reference = stored_reference(session)
    except FitNeeded:
        return None
    ids = select(Trial.id).join(Subject, Subject.id == Trial.subject_id)
    analyses = stored_analyses(session, ids.where(Subject.role == SubjectRole.SURGEON), reference)
    scores = [
        float(a["predictions"][CONSENSUS]["score"])
        for a in analyses.values()
        if CONSENSUS in a.get("predictions", {})
    ]
    return {"mean_score": sum(scores) / len(scores), "n": len(scores)} if scores else None


def subject_progress(session: Session, principal: Principal, subject_id: int) -> dict[str, Any]:
    """A subject's outcomes, sequential tests, learning curve, retention comparison, and their
    goals and self-assessments against the model and the raters."""
    subject = session.get(Subject, subject_id)
    if subject is None:
        raise missing("subject", subject_id)
    ensure_can_read_subject(session, principal, subject)
    criterion = criteria.current(session, subject.cohort_id)
    rows = trial_rows(session, [subject.id])[subject.id]
    stored = stored_events(session, [subject.id])[subject.id]
    return summarise(subject, rows, criterion, stored) | {
        "cohort_id": subject.cohort_id,
        "experts_level": experts_level(session),
        "self_assessment": goals.self_against_others(session, [r.trial for r in rows]),
    }


def cohort_progress(session: Session, principal: Principal, cohort_id: int) -> dict[str, Any]:
    """The cohort's progression table (instructors and admins): per subject proficient,
    trials-to-proficiency, stuck, relapsed; the instructors' alerts; the medians."""
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    if session.get(Cohort, cohort_id) is None or not can_see_cohort(session, principal, cohort_id):
        raise missing("cohort", cohort_id)
    subjects = session.scalars(
        select(Subject)
        .where(Subject.cohort_id == cohort_id, subject_visibility(principal))
        .order_by(Subject.code)
    ).all()
    criterion = criteria.current(session, cohort_id)
    rows = trial_rows(session, [s.id for s in subjects])
    stored = stored_events(session, [s.id for s in subjects])
    table, alerts, recorded = [], [], []
    for subject in subjects:
        summary = summarise(subject, rows[subject.id], criterion, stored[subject.id])
        tests = summary["tests"]
        table.append(
            {
                "subject_id": subject.id,
                "code": subject.code,
                "judged": summary["judged"],
                "proficient": bool(tests and tests["proficient"]),
                "trials_to_proficiency": tests["proficient_at"]["number"]
                if tests and tests["proficient_at"]
                else None,
                "stuck": bool(tests and tests["stuck"]),
                "relapsed": bool(tests and tests["relapse_at"]),
                "competence_at": tests["competence_at"]["number"]
                if tests and tests["competence_at"]
                else None,
            }
        )
        alerts += [
            a | {"subject_id": subject.id, "code": subject.code}
            for a in (tests or {}).get("alerts", [])
        ]
        recorded += [
            e | {"subject_id": subject.id, "code": subject.code} for e in stored[subject.id]
        ]
    reached = [r["trials_to_proficiency"] for r in table if r["trials_to_proficiency"] is not None]
    return {
        "cohort_id": cohort_id,
        "criterion": None if criterion is None else criteria.criterion_read(criterion),
        "subjects": table,
        "alerts": alerts,
        "events": sorted(recorded, key=lambda e: e["id"]),
        "median_trials_to_proficiency": median(reached) if reached else None,
        "proficient": len(reached),
        "stuck": sum(r["stuck"] for r in table),
        "relapsed": sum(r["relapsed"] for r in table),
    }
