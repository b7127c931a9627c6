"""Each trial's outcome under the criterion in force when its analysis is stored (issue 24 item 2).

``record_outcome`` is called by ``services.assessment.fitting.store_fit``, the one place every fit
is stored, so an upload, an import, the live page's fit and a re-analysis all judge the trial
alike. The outcome names the criterion version that judged it; a later version never rewrites it.
A trial fitted while its cohort had no criterion has no outcome: ``assess_unjudged`` judges such
trials by the current version on an instructor's request, leaving judged ones as they are.
A trial waiting for a campaign's consensus is judged when its last needed final rating is
stored (``judge_rated_trial``, called by ``campaigns.ratings``), or when the campaign is closed
without it (``judge_closed_campaign``: its campaign part fails, the ratings being incomplete).
Storing outcomes records the proficiency and relapse they make (``events``) in the same
transaction.
"""

from __future__ import annotations

from typing import Any, TypeGuard

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from forceskill.analysis.assessment import CONSENSUS
from forceskill.services.accounts import audit
from forceskill.services.accounts.access import Principal, ensure_can_manage_cohort, missing
from forceskill.services.assessment import evidence_answers, reference_evidence
from forceskill.services.assessment.fitting import PREDICTIONS_FORMAT
from forceskill.services.assessment.stored import FitNeeded, stored_reference
from forceskill.services.campaigns.consensus import Consensus, trial_consensus
from forceskill.services.progression import criteria, events, site_standard
from forceskill.storage.models import (
    Cohort,
    ModelFit,
    ReferenceModel,
    Subject,
    Trial,
    TrialFeatures,
    TrialStatus,
)
from forceskill.storage.models_campaigns import CampaignItem
from forceskill.storage.models_criteria import ProgressionCriterion, TrialOutcome


def evaluate(
    rule: dict[str, Any],
    features: dict[str, float],
    consensus: dict[str, Any] | None,
    rated: Consensus | None = None,
) -> tuple[bool, dict[str, Any]]:
    """(success, detail) of one analysis under a stored rule; pure.

    ``detail`` holds each part's value and whether it was met; a score part reads
    ``consensus``, the consensus prediction as the reference's evidence allows it (its score, or
    its CV+ interval's lower bound; None where the evidence does not call it reliable, which
    fails the part), a feature part each feature against the standard copied into the rule, a
    campaign part ``rated``, the trial's consensus rating in the rule's campaign (none, not an
    item of it or its ratings incomplete, fails the part).
    """
    parts: dict[str, Any] = {}
    if rule.get("score") is not None:
        score_rule = rule["score"]
        answer = consensus or {}
        value = answer.get("low") if score_rule["lower_bound"] else answer.get("score")
        parts["score"] = {
            "value": value,
            "threshold": score_rule["threshold"],
            "lower_bound": score_rule["lower_bound"],
            "met": value is not None and value >= score_rule["threshold"],
        }
    if rule.get("features") is not None:
        checks = [
            {
                "name": s["name"],
                "value": float(features[s["name"]]),
                "met": site_standard.meets(s, float(features[s["name"]])),
            }
            for s in rule["features"]["standards"]
        ]
        parts["features"] = {"checks": checks, "met": all(c["met"] for c in checks)}
    if rule.get("campaign") is not None:
        value = None if rated is None else rated.value
        parts["campaign"] = {
            "campaign_id": rule["campaign"]["campaign_id"],
            "value": value,
            "in_campaign": bool(rated and rated.in_campaign),
            "ratings": None if rated is None else rated.n_final,
            "threshold": rule["campaign"]["threshold"],
            "met": value is not None and value >= rule["campaign"]["threshold"],
        }
    met = [p["met"] for p in parts.values()]
    success = all(met) if rule["combine"] == "all" else any(met)
    return success, {"parts": parts, "combine": rule["combine"]}


def consensus_answer(
    session: Session, reference_row: ReferenceModel, analysis: dict[str, Any]
) -> dict[str, Any] | None:
    """The trial's consensus prediction as the reference's stored evidence allows it
    (``score`` and ``low``, None where not reliable), or None while that evidence is not
    stored: then a score part cannot be judged yet."""
    answers = evidence_answers.trial_answers(session, reference_row, analysis["parameters"])
    if answers["state"] != reference_evidence.READY:
        return None
    record = answers["targets"].get(CONSENSUS) or {}
    return {"score": record.get("score"), "low": record.get("low")}


def _store(
    session: Session,
    trial_id: int,
    fit_id: int,
    criterion: ProgressionCriterion,
    reference_row: ReferenceModel,
    analysis: dict[str, Any],
) -> TrialOutcome | None:
    """Store the outcome of one analysis; None (nothing stored) when the rule has a score part
    and the reference's evidence is not stored yet, or a campaign part and the trial, an item
    of that open campaign, has not all its ratings yet."""
    consensus = consensus_answer(session, reference_row, analysis)
    if consensus is None and criterion.rule.get("score") is not None:
        return None
    campaign = criterion.rule.get("campaign")
    rated = (
        None if campaign is None else trial_consensus(session, campaign["campaign_id"], trial_id)
    )
    if rated is not None and rated.waiting:
        return None
    success, detail = evaluate(criterion.rule, analysis["features"], consensus, rated)
    row = TrialOutcome(
        trial_id=trial_id,
        model_fit_id=fit_id,
        criterion_id=criterion.id,
        success=success,
        score=(consensus or {}).get("score"),
        score_low=(consensus or {}).get("low"),
        detail=detail,
    )
    session.add(row)
    return row


def record_outcome(
    session: Session,
    trial: Trial,
    fit: ModelFit,
    reference_row: ReferenceModel,
    analysis: dict[str, Any],
) -> TrialOutcome | None:
    """Judge a fit just stored by its cohort's criterion in force; None when there is none, or
    when its score part waits for the reference's evidence (judged later by
    :func:`assess_unjudged`)."""
    criterion = criteria.current(session, trial.subject.cohort_id)
    if criterion is None:
        return None
    row = _store(session, trial.id, fit.id, criterion, reference_row, analysis)
    session.flush()
    if row is not None:
        events.record(session, [trial.subject_id], criterion, "outcome")
    return row


def _judge_unjudged(
    session: Session, criterion: ProgressionCriterion, scope: Any
) -> list[TrialOutcome]:
    """Judge by ``criterion`` the fitted trials in ``scope`` (a condition on Trial and Subject)
    whose newest fit on the active reference has no outcome; record the events they make."""
    reference = stored_reference(session)
    newest = (
        select(func.max(ModelFit.id))
        .join(TrialFeatures, TrialFeatures.model_fit_id == ModelFit.id)
        .join(Trial, Trial.id == ModelFit.trial_id)
        .join(Subject, Subject.id == Trial.subject_id)
        .where(scope, Trial.status == TrialStatus.FITTED)
        .where(TrialFeatures.reference_model_id == reference.id)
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
        .order_by(ModelFit.id)
    ).all()
    rows = [r for r in rows if r[2].predictions.get("format") == PREDICTIONS_FORMAT]
    stored = [
        row
        for fit_id, trial_id, features in rows
        if (row := _store(session, trial_id, fit_id, criterion, reference, dict(features.features)))
    ]
    session.flush()
    subjects = {session.get_one(Trial, r.trial_id).subject_id for r in stored}
    events.record(session, sorted(subjects), criterion, "outcome")
    return stored


def assess_unjudged(session: Session, principal: Principal, cohort_id: int) -> dict[str, Any]:
    """Judge the cohort's fitted trials whose newest fit has no outcome by the current version
    (instructors and admins); audited. Outcomes already stored are left as they are."""
    if session.get(Cohort, cohort_id) is None:
        raise missing("cohort", cohort_id)
    ensure_can_manage_cohort(session, principal, cohort_id)
    criterion = criteria.current(session, cohort_id)
    if criterion is None:
        return {"cohort_id": cohort_id, "criterion_id": None, "judged": 0}
    judged_now = len(_judge_unjudged(session, criterion, Subject.cohort_id == cohort_id))
    audit.record(
        session,
        principal.user,
        "assess_unjudged_trials",
        "cohort",
        cohort_id,
        criterion_id=criterion.id,
        judged=judged_now,
    )
    return {"cohort_id": cohort_id, "criterion_id": criterion.id, "judged": judged_now}


def _waits_on(
    criterion: ProgressionCriterion | None, campaign_id: int
) -> TypeGuard[ProgressionCriterion]:
    """Whether ``criterion`` (a cohort's version in force, or none) has a campaign part on
    ``campaign_id``: only then do that campaign's ratings judge the cohort's trials."""
    part = None if criterion is None else criterion.rule.get("campaign")
    return part is not None and part["campaign_id"] == campaign_id


def judge_rated_trial(session: Session, campaign_id: int, trial_id: int) -> TrialOutcome | None:
    """A final rating of ``trial_id`` was stored in a campaign: judge the trial now if it was
    waiting for that campaign's consensus under its cohort's version in force (in the rating's
    transaction); its outcome, or None when nothing was judged."""
    trial = session.get(Trial, trial_id)
    if trial is None:
        return None
    criterion = criteria.current(session, trial.subject.cohort_id)
    if not _waits_on(criterion, campaign_id):
        return None
    try:
        stored = _judge_unjudged(session, criterion, Trial.id == trial_id)
    except FitNeeded:  # no reference: the trial has no fit to judge
        return None
    return stored[0] if stored else None


def judge_closed_campaign(session: Session, campaign_id: int) -> list[TrialOutcome]:
    """The campaign was closed: judge its trials still waiting for its consensus, cohort by
    cohort where the criterion in force names this campaign (one without all its final ratings
    fails the campaign part now; a judged one stays as it is). A few queries per cohort."""
    items = session.execute(
        select(Subject.cohort_id, CampaignItem.trial_id)
        .join(Trial, Trial.id == CampaignItem.trial_id)
        .join(Subject, Subject.id == Trial.subject_id)
        .where(CampaignItem.campaign_id == campaign_id)
    ).all()
    by_cohort: dict[int, list[int]] = {}
    for cohort_id, trial_id in items:
        by_cohort.setdefault(cohort_id, []).append(trial_id)
    judged: list[TrialOutcome] = []
    for cohort_id, trial_ids in sorted(by_cohort.items()):
        criterion = criteria.current(session, cohort_id)
        if not _waits_on(criterion, campaign_id):
            continue
        try:
            judged += _judge_unjudged(session, criterion, Trial.id.in_(trial_ids))
        except FitNeeded:  # no reference: no trial has a fit to judge
            return judged
    return judged
