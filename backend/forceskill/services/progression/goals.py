"""A trainee's goal for a trial and their self-assessment of it (issue 24 item 6).

Before a trial records to its end (while it is ``recording``) its trainee may set a goal: a
sentence and, optionally, a measurable target on one of the trial's force metrics (say peak force
below 3 N), judged on the trial's stored fit when it is in newtons. Once the trial is complete the
trainee rates it on the analyses' 0-3 scale with an optional comment. Only the trainee whose
subject cut the trial sets either; every change is audited. The subject report puts the
self-assessment beside the model's predicted score and the raters' scores.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from forceskill.analysis.assessment import CONSENSUS
from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal
from forceskill.services.assessment.stored import FitNeeded, stored_analyses, stored_reference
from forceskill.services.catalog.trials import get_trial
from forceskill.services.errors import Conflict, Forbidden, InvalidInput
from forceskill.storage.base import utcnow
from forceskill.storage.models import Rating, Trial, TrialStatus
from forceskill.storage.models_criteria import TrialGoal

GOAL_METRICS = {
    "peak_force": ("peak force", "N"),
    "mean_force": ("mean force", "N"),
    "force_sd": ("force SD", "N"),
    "mean_abs_derivative": ("mean |dF/dt|", "N/s"),
}
"""The force metrics a goal may target (``analysis.metrics.ForceMetrics``), with their units."""
Comparison = Literal["below", "above"]
MAX_TEXT = 200
MAX_COMMENT = 2000


class GoalTooLate(Conflict):
    """A goal asked for once the trial has stopped recording."""

    code = "goal_too_late"


class SelfAssessmentTooSoon(Conflict):
    """A self-assessment asked for while the trial still records."""

    code = "self_assessment_too_soon"


def _own_trial(session: Session, principal: Principal, trial_id: int) -> Trial:
    """The trial, if the caller is the trainee whose subject cut it (404 unseen, else 403)."""
    trial = get_trial(session, principal, trial_id)
    if trial.subject.user_id != principal.user.id:
        raise Forbidden("only the trainee who cuts a trial sets its goal and rates it")
    return trial


def _row(session: Session, trial_id: int) -> TrialGoal:
    row = session.get(TrialGoal, trial_id)
    if row is None:
        row = TrialGoal(trial_id=trial_id, text="", self_comment="")
        session.add(row)
    return row


def set_goal(
    session: Session,
    principal: Principal,
    trial_id: int,
    *,
    text: str,
    metric: str | None,
    comparison: Comparison | None,
    value: float | None,
) -> dict[str, Any]:
    """Set the trial's goal while it records (its trainee only); audited."""
    trial = _own_trial(session, principal, trial_id)
    if trial.status is not TrialStatus.RECORDING:
        raise GoalTooLate("a goal is set before the trial: this one has stopped recording")
    measurable = (metric, comparison, value)
    if any(v is not None for v in measurable) and any(v is None for v in measurable):
        raise InvalidInput("a measurable goal needs its metric, comparison and value together")
    if metric is not None and metric not in GOAL_METRICS:
        raise InvalidInput(f"the metric must be one of {', '.join(GOAL_METRICS)}")
    if value is not None and not (math.isfinite(value) and value > 0):
        raise InvalidInput("the goal's value must be a positive number")
    if not text.strip() and metric is None:
        raise InvalidInput("a goal needs a sentence or a measurable target")
    row = _row(session, trial.id)
    row.text, row.metric, row.comparison, row.value = text.strip(), metric, comparison, value
    row.goal_set_at = utcnow()
    session.flush()
    audit.record(
        session, principal.user, "set_trial_goal", "trial", trial.id, metric=metric, value=value
    )
    return goal_read(session, trial)


def rate_self(
    session: Session, principal: Principal, trial_id: int, *, score: int, comment: str
) -> dict[str, Any]:
    """The trainee's 0-3 score of their completed trial (their own only); audited."""
    trial = _own_trial(session, principal, trial_id)
    if trial.status is TrialStatus.RECORDING:
        raise SelfAssessmentTooSoon("rate the trial once it has been recorded to its end")
    if not 0 <= score <= 3:
        raise InvalidInput("the self-assessment is a score from 0 to 3")
    row = _row(session, trial.id)
    row.self_score, row.self_comment, row.self_rated_at = score, comment.strip(), utcnow()
    session.flush()
    audit.record(session, principal.user, "self_assess_trial", "trial", trial.id, score=score)
    return goal_read(session, trial)


def _met(row: TrialGoal, trial: Trial, analysis: dict[str, Any] | None) -> tuple[bool | None, str]:
    """Whether the measurable goal was met, or None with the reason it cannot be judged."""
    if row.metric is None or row.value is None:
        return None, "no measurable target"
    if analysis is None:
        return None, "the trial has no stored fit yet"
    if not trial.calibrated:
        return None, "the trial's force is not in newtons"
    measured = float(analysis["metrics"][row.metric])
    met = measured < row.value if row.comparison == "below" else measured > row.value
    name, unit = GOAL_METRICS[row.metric]
    return met, f"{name} {measured:.2f} {unit}, {row.comparison} {row.value:g} {unit} asked"


def _read(trial: Trial, row: TrialGoal | None, analysis: dict[str, Any] | None) -> dict[str, Any]:
    if row is None:
        return {"trial_id": trial.id, "goal": None, "self_assessment": None}
    met, reason = _met(row, trial, analysis)
    return {
        "trial_id": trial.id,
        "goal": None
        if row.goal_set_at is None
        else {
            "text": row.text,
            "metric": row.metric,
            "comparison": row.comparison,
            "value": row.value,
            "unit": GOAL_METRICS[row.metric][1] if row.metric else None,
            "met": met,
            "judged": reason,
            "set_at": row.goal_set_at,
        },
        "self_assessment": None
        if row.self_rated_at is None
        else {"score": row.self_score, "comment": row.self_comment, "at": row.self_rated_at},
    }


def _analyses(session: Session, trial_ids: Sequence[int]) -> dict[int, dict[str, Any]]:
    try:
        return stored_analyses(session, trial_ids, stored_reference(session))
    except FitNeeded:
        return {}


def goal_read(session: Session, trial: Trial) -> dict[str, Any]:
    """The trial's goal (with whether it was met) and self-assessment."""
    analysis = _analyses(session, [trial.id]).get(trial.id)
    return _read(trial, session.get(TrialGoal, trial.id), analysis)


def trial_goal(session: Session, principal: Principal, trial_id: int) -> dict[str, Any]:
    """The goal and self-assessment of a trial the caller may read."""
    return goal_read(session, get_trial(session, principal, trial_id))


def self_against_others(session: Session, trials: Sequence[Trial]) -> list[dict[str, Any]]:
    """Per trial (in the order given): its goal, the trainee's own score, the model's predicted
    consensus score and the raters' mean score (all 0-3), in three queries."""
    ids = [t.id for t in trials]
    goals = {
        g.trial_id: g for g in session.scalars(select(TrialGoal).where(TrialGoal.trial_id.in_(ids)))
    }
    scored = session.execute(
        select(Rating.trial_id, func.avg(Rating.score), func.count(Rating.score))
        .where(Rating.trial_id.in_(ids), Rating.score.is_not(None))
        .group_by(Rating.trial_id)
    )
    raters = {trial_id: (mean, n) for trial_id, mean, n in scored}
    analyses = _analyses(session, ids)
    rows = []
    for trial in trials:
        analysis = analyses.get(trial.id)
        consensus = (analysis or {}).get("predictions", {}).get(CONSENSUS)
        mean, n = raters.get(trial.id, (None, 0))
        rows.append(
            _read(trial, goals.get(trial.id), analysis)
            | {
                "label": trial.label,
                "model_score": None if consensus is None else float(consensus["score"]),
                "raters_mean": None if mean is None else float(mean),
                "raters_n": int(n),
            }
        )
    return rows
