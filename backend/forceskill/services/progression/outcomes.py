"""Each trial's outcome under the criterion in force when its analysis is stored (issue 24 item 2).

``record_outcome`` is called by ``services.assessment.fitting.store_fit``, the one place every fit
is stored, so an upload, an import, the live page's fit and a re-analysis all judge the trial
alike. The outcome names the criterion version that judged it; a later version never rewrites it.
A trial fitted while its cohort had no criterion has no outcome: ``assess_unjudged`` judges such
trials by the current version on an instructor's request, leaving judged ones as they are.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from forceskill.analysis.assessment import CONSENSUS
from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal, ensure_can_manage_cohort, missing
from forceskill.services.assessment.fitting import PREDICTIONS_FORMAT
from forceskill.services.assessment.stored import stored_reference
from forceskill.services.progression import criteria, site_standard
from forceskill.storage.models import (
    Cohort,
    ModelFit,
    Subject,
    Trial,
    TrialFeatures,
    TrialStatus,
)
from forceskill.storage.models_criteria import ProgressionCriterion, TrialOutcome


def evaluate(rule: dict[str, Any], analysis: dict[str, Any]) -> tuple[bool, dict[str, Any]]:
    """(success, detail) of one analysis under a stored rule; pure.

    ``detail`` holds each part's value and whether it was met; a score part reads the consensus
    prediction (its score, or its interval's lower bound), a feature part each feature against
    the standard copied into the rule.
    """
    consensus = analysis.get("predictions", {}).get(CONSENSUS)
    parts: dict[str, Any] = {}
    if rule.get("score") is not None:
        score_rule = rule["score"]
        value = None
        if consensus is not None:
            value = float(consensus["low"] if score_rule["lower_bound"] else consensus["score"])
        parts["score"] = {
            "value": value,
            "threshold": score_rule["threshold"],
            "lower_bound": score_rule["lower_bound"],
            "met": value is not None and value >= score_rule["threshold"],
        }
    if rule.get("features") is not None:
        features = analysis["features"]
        checks = [
            {
                "name": s["name"],
                "value": float(features[s["name"]]),
                "met": site_standard.meets(s, float(features[s["name"]])),
            }
            for s in rule["features"]["standards"]
        ]
        parts["features"] = {"checks": checks, "met": all(c["met"] for c in checks)}
    met = [p["met"] for p in parts.values()]
    success = all(met) if rule["combine"] == "all" else any(met)
    return success, {"parts": parts, "combine": rule["combine"]}


def _store(
    session: Session, trial_id: int, fit_id: int, criterion: ProgressionCriterion, analysis: dict
) -> TrialOutcome:
    success, detail = evaluate(criterion.rule, analysis)
    consensus = analysis.get("predictions", {}).get(CONSENSUS) or {}
    row = TrialOutcome(
        trial_id=trial_id,
        model_fit_id=fit_id,
        criterion_id=criterion.id,
        success=success,
        score=consensus.get("score"),
        score_low=consensus.get("low"),
        detail=detail,
    )
    session.add(row)
    return row


def record_outcome(
    session: Session, trial: Trial, fit: ModelFit, analysis: dict[str, Any]
) -> TrialOutcome | None:
    """Judge a fit just stored by its cohort's criterion in force; None when there is none."""
    criterion = criteria.current(session, trial.subject.cohort_id)
    if criterion is None:
        return None
    row = _store(session, trial.id, fit.id, criterion, analysis)
    session.flush()
    return row


def assess_unjudged(session: Session, principal: Principal, cohort_id: int) -> dict[str, Any]:
    """Judge the cohort's fitted trials whose newest fit has no outcome by the current version
    (instructors and admins); audited. Outcomes already stored are left as they are."""
    if session.get(Cohort, cohort_id) is None:
        raise missing("cohort", cohort_id)
    ensure_can_manage_cohort(session, principal, cohort_id)
    criterion = criteria.current(session, cohort_id)
    if criterion is None:
        return {"cohort_id": cohort_id, "criterion_id": None, "judged": 0}
    reference = stored_reference(session)
    newest = (
        select(func.max(ModelFit.id))
        .join(TrialFeatures, TrialFeatures.model_fit_id == ModelFit.id)
        .join(Trial, Trial.id == ModelFit.trial_id)
        .join(Subject, Subject.id == Trial.subject_id)
        .where(
            Subject.cohort_id == cohort_id,
            Trial.status == TrialStatus.FITTED,
            TrialFeatures.reference_model_id == reference.id,
        )
        .group_by(ModelFit.trial_id)
    )
    judged = select(TrialOutcome.model_fit_id)
    rows = session.execute(
        select(ModelFit.id, ModelFit.trial_id, TrialFeatures)
        .join(TrialFeatures, TrialFeatures.model_fit_id == ModelFit.id)
        .where(
            ModelFit.id.in_(newest),
            TrialFeatures.reference_model_id == reference.id,
            ModelFit.id.not_in(judged),
        )
    ).all()
    rows = [r for r in rows if r[2].predictions.get("format") == PREDICTIONS_FORMAT]
    for fit_id, trial_id, features in rows:
        analysis = dict(features.features) | {"predictions": features.predictions["predictions"]}
        _store(session, trial_id, fit_id, criterion, analysis)
    session.flush()
    audit.record(
        session,
        principal.user,
        "assess_unjudged_trials",
        "cohort",
        cohort_id,
        criterion_id=criterion.id,
        judged=len(rows),
    )
    return {"cohort_id": cohort_id, "criterion_id": criterion.id, "judged": len(rows)}
