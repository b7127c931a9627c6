"""The forceskill xAPI profile: verbs, activity types, extensions, and the statements built of
them (docs/xapi.md). Pure: values in, statement dicts out, nothing read or written.

Verbs are ADL's where one fits (``relapsed`` has none: it is a name under ``urn:forceskill``);
activity types and extensions are names under ``urn:forceskill`` (identifiers, not addresses).
Learners are accounts on this site named by their subject code.
"""

from __future__ import annotations

from collections.abc import Mapping
from datetime import datetime
from typing import Any

PROFILE = "urn:forceskill:xapi"
VERB_COMPLETED = "http://adlnet.gov/expapi/verbs/completed"
VERB_SCORED = "http://adlnet.gov/expapi/verbs/scored"
VERB_MASTERED = "http://adlnet.gov/expapi/verbs/mastered"
VERB_RELAPSED = f"{PROFILE}:verb:relapsed"
TYPE_TRIAL = f"{PROFILE}:activity-type:trial"
TYPE_RETENTION_TEST = f"{PROFILE}:activity-type:retention-test"
TYPE_COHORT = f"{PROFILE}:activity-type:cohort"
EXT_FEATURES = f"{PROFILE}:extension:features"
EXT_PREDICTIONS = f"{PROFILE}:extension:predictions"
EXT_INCISIONS = f"{PROFILE}:extension:incisions"
EXT_ATTEMPT = f"{PROFILE}:extension:attempt"
EXT_REFERENCE = f"{PROFILE}:extension:reference-version"
EXT_FEEDBACK = f"{PROFILE}:extension:feedback-schedule"
EXT_RATING = f"{PROFILE}:extension:rating-id"
EXT_RAW_SCORE = f"{PROFILE}:extension:raw-score"
EXT_CRITERION = f"{PROFILE}:extension:criterion"
EXT_PRACTICE_TRIAL = f"{PROFILE}:extension:practice-trial"
EXT_CUSUM = f"{PROFILE}:extension:cusum"
EXT_EVENT = f"{PROFILE}:extension:progression-event-id"
PREDICTION_KEYS = ("score", "low", "high", "level", "reliable")
PLATFORM = "forceskill"


def learner(site_url: str, subject_code: str) -> dict[str, Any]:
    """The xAPI agent of a subject: an account on this site named by the subject's code."""
    return {"objectType": "Agent", "account": {"homePage": site_url, "name": subject_code}}


def expert_agent(site_url: str, code: str, name: str) -> dict[str, Any]:
    """The xAPI agent of an expert rater: an account ``expert:<code>`` on this site."""
    return {
        "objectType": "Agent",
        "name": name,
        "account": {"homePage": site_url, "name": f"expert:{code}"},
    }


def trial_activity(site_url: str, trial_id: int, label: str, retention: bool) -> dict[str, Any]:
    """A trial as an activity, identified by its report page's URL."""
    kind = TYPE_RETENTION_TEST if retention else TYPE_TRIAL
    name = f"{'Retention test' if retention else 'Trial'} {label}"
    return {
        "objectType": "Activity",
        "id": f"{site_url}trial?id={trial_id}",
        "definition": {"type": kind, "name": {"en-US": name}},
    }


def _cohort_grouping(site_url: str, cohort_id: int, name: str) -> dict[str, Any]:
    activity = {
        "objectType": "Activity",
        "id": f"{site_url}cohort?id={cohort_id}",
        "definition": {"type": TYPE_COHORT, "name": {"en-US": name}},
    }
    return {"grouping": [activity]}


def _verb(iri: str, word: str) -> dict[str, Any]:
    return {"id": iri, "display": {"en-US": word}}


def predictions_extension(predictions: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """Per target (expert or consensus) the predicted 0-3 score and its interval (null where the
    reference's evidence does not call the target reliable) and that verdict."""
    return {
        target: {key: answer.get(key) for key in PREDICTION_KEYS}
        for target, answer in predictions.items()
    }


def completed(
    statement_id: str,
    at: datetime,
    site_url: str,
    *,
    subject_code: str,
    cohort: tuple[int, str],
    trial: tuple[int, str, int],
    retention: bool,
    feedback: str,
    reference_version: str,
    n_incisions: int,
    features: Mapping[str, float],
    predictions: Mapping[str, Mapping[str, Any]],
) -> dict[str, Any]:
    """A subject completed a trial: its analysis is stored. ``trial`` is (id, label, attempt);
    features and predicted scores ride as result extensions."""
    trial_id, label, attempt = trial
    return {
        "id": statement_id,
        "timestamp": at.isoformat(),
        "actor": learner(site_url, subject_code),
        "verb": _verb(VERB_COMPLETED, "completed"),
        "object": trial_activity(site_url, trial_id, label, retention),
        "result": {
            "completion": True,
            "extensions": {
                EXT_FEATURES: dict(features),
                EXT_PREDICTIONS: predictions_extension(predictions),
                EXT_INCISIONS: n_incisions,
            },
        },
        "context": {
            "platform": PLATFORM,
            "contextActivities": _cohort_grouping(site_url, *cohort),
            "extensions": {
                EXT_ATTEMPT: attempt,
                EXT_REFERENCE: reference_version,
                EXT_FEEDBACK: feedback,
            },
        },
    }


def scored(
    statement_id: str,
    at: datetime,
    site_url: str,
    *,
    subject_code: str,
    cohort: tuple[int, str],
    trial: tuple[int, str, bool],
    expert: tuple[str, str],
    rating_id: int,
    score: float | None,
    scale: tuple[float, float],
    raw: tuple[float, float] | None,
) -> dict[str, Any]:
    """An expert rated a subject's trial: the subject scored ``score`` on ``scale`` (0-3), by
    the expert named as the context's instructor. ``trial`` is (id, label, retention test)."""
    low, high = scale
    result: dict[str, Any] = {}
    if score is not None:
        result["score"] = {"raw": score, "min": low, "max": high}
        if high > low:
            result["score"]["scaled"] = (score - low) / (high - low)
    if raw is not None:
        result["extensions"] = {EXT_RAW_SCORE: {"score": raw[0], "max": raw[1]}}
    statement = {
        "id": statement_id,
        "timestamp": at.isoformat(),
        "actor": learner(site_url, subject_code),
        "verb": _verb(VERB_SCORED, "scored"),
        "object": trial_activity(site_url, *trial),
        "context": {
            "platform": PLATFORM,
            "instructor": expert_agent(site_url, *expert),
            "contextActivities": _cohort_grouping(site_url, *cohort),
            "extensions": {EXT_RATING: rating_id},
        },
    }
    return statement | ({"result": result} if result else {})


def _progression_context(
    site_url: str, cohort: tuple[int, str], criterion: Mapping[str, Any], event_id: int
) -> dict[str, Any]:
    return {
        "platform": PLATFORM,
        "contextActivities": _cohort_grouping(site_url, *cohort),
        "extensions": {EXT_CRITERION: dict(criterion), EXT_EVENT: event_id},
    }


def progression(
    statement_id: str,
    at: datetime,
    site_url: str,
    *,
    subject_code: str,
    cohort: tuple[int, str],
    trial: tuple[int, str],
    number: int,
    criterion: Mapping[str, Any],
    event_id: int,
    cusum: tuple[float, float] | None,
) -> dict[str, Any]:
    """A progression event under a criterion version at ``trial`` (id, label), the
    ``number``-th judged practice trial. Without ``cusum``: ``mastered``, the trial completed
    the run of ``criterion["streak"]`` successes. With ``cusum`` (score, limit there):
    ``relapsed``, the Bernoulli CUSUM restarted at proficiency reached its limit."""
    extensions: dict[str, Any] = {EXT_PRACTICE_TRIAL: number}
    if cusum is None:
        verb = _verb(VERB_MASTERED, "mastered")
    else:
        verb = _verb(VERB_RELAPSED, "relapsed")
        extensions[EXT_CUSUM] = {"score": cusum[0], "limit": cusum[1]}
    return {
        "id": statement_id,
        "timestamp": at.isoformat(),
        "actor": learner(site_url, subject_code),
        "verb": verb,
        "object": trial_activity(site_url, *trial, False),
        "result": {"success": cusum is None, "extensions": extensions},
        "context": _progression_context(site_url, cohort, criterion, event_id),
    }
