"""Report data assembled from trials, fits, the reference and ratings, for the report figures.

Each report is a frozen dataclass of plain values (lists, dicts, numbers): the figure builders in
``forceskill.views`` draw them without touching the database.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import date, datetime
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session, selectinload

from forceskill.analysis.evidence import not_reliable_sentence
from forceskill.analysis.features import PARAMETER_NAMES
from forceskill.analysis.force_model import ForceModelFit, prepare_profiles
from forceskill.analysis.pipeline import SURGEON_ROLE, ReferenceModel
from forceskill.analysis.stability import incision_logliks, poorly_described
from forceskill.analysis.surgeon_range import SurgeonRange, surgeon_range
from forceskill.services.accounts.access import Principal
from forceskill.services.assessment import (
    analytics,
    evidence_answers,
    fitting,
    reference_evidence,
    stored,
)
from forceskill.services.assessment.proficiency_standard import (
    StandardMethod,
    judged,
    meets,
    proficiency_standard,
)
from forceskill.services.assessment.score_exclusions import NONE, Exclusion
from forceskill.services.catalog import subjects, trials
from forceskill.services.errors import InvalidInput
from forceskill.storage.models import Trial, UserRole

SYNTHETIC_DRAWS = 100


@dataclass(frozen=True)
class TrialReport:
    """One trial with its fit: the inputs of ``views.trial.trial_figures``.

    Profiles are (n_incisions, n_samples_i) lists; ``fitted_*`` are the equal-length profiles
    the model saw (cropped to the fit's window), normalised and in the report's unit.
    """

    trial_id: int
    label: str
    subject_id: int
    subject_code: str
    calibrated: bool
    reference_force_n: float
    dt: float
    sides: list[str]
    profiles_newton: list[list[float]] | None
    profiles_normalised: list[list[float]]
    fitted_normalised: list[list[float]]
    fitted_observed: list[list[float]]
    fit: dict[str, Any]
    analysis: dict[str, Any]
    evidence: dict[str, Any]  # evidence_answers.trial_answers: what the scores may claim
    standard: dict[str, Any]  # proficiency_standard with ``judged``: this trial against it
    synthetic_force: list[list[float]]
    reference_features: list[list[float]]
    reference_roles: list[str]
    reference_labels: list[str]
    surgeon_ranges: dict[str, SurgeonRange] = field(default_factory=dict)
    surgeon_drop_every_s: tuple[float, float] | None = None
    unstable_incisions: list[int] = field(default_factory=list)

    @property
    def unit(self) -> str:
        return "newton" if self.calibrated else "normalised"

    @property
    def force_scale(self) -> float:
        return self.reference_force_n if self.calibrated else 1.0


def _is_calibrated(trial: Trial) -> bool:
    return trial.calibrated and all(i.force_n is not None for i in trial.incisions)


def surgeon_drop_interval(reference: ReferenceModel) -> tuple[float, float] | None:
    """The surgeons' range of the mean time between sudden drops, ``dt / (1 - q22)`` (s)."""
    dt = float(reference.fit_settings["dt"])
    q22 = PARAMETER_NAMES.index("q22")
    span = surgeon_range(
        [
            dt / (1.0 - p[q22])
            for p, role in zip(reference.parameters, reference.roles, strict=True)
            if role == SURGEON_ROLE and p[q22] < 1.0
        ]
    )
    return None if span is None else (span.low, span.high)


def _unstable_incisions(fit: dict[str, Any], fitted: np.ndarray) -> list[int]:
    """1-based numbers of the incisions the fit describes worst (robust outliers)."""
    model = ForceModelFit.from_dict(fit)
    return [i + 1 for i in poorly_described(incision_logliks(model, fitted))]


def trial_report(
    session: Session, principal: Principal, trial_id: int, method: StandardMethod
) -> TrialReport:
    """The report data of a trial the caller may see, from its stored fit (409 without one),
    judged against the site's proficiency standard set by `method`.

    It reads the trial, its incisions, its fit and the reference: nothing about the cohort, so
    its cost does not grow with the number of trials stored.
    """
    trial = trials.get_trial(session, principal, trial_id)
    reference_row = stored.stored_reference(session)
    outcome = stored.stored_fit(session, trial, reference_row)
    reference = fitting.reference_of(reference_row)
    profiles, scale = fitting.trial_profiles(trial)
    window = outcome.fit.parameters["settings"]["window"]
    cropped = prepare_profiles(profiles, window)
    calibrated = _is_calibrated(trial)
    synthetic = analytics.synthetic_profiles(trial, outcome.fit.parameters, SYNTHETIC_DRAWS, 0)
    standard = proficiency_standard(session, method, reference_row)
    return TrialReport(
        trial_id=trial.id,
        label=trial.label,
        subject_id=trial.subject_id,
        subject_code=trial.subject.code,
        calibrated=calibrated,
        reference_force_n=trial.reference_force_n,
        dt=1.0 / trial.sample_rate_hz,
        sides=[i.side.value for i in trial.incisions],
        profiles_newton=[list(i.force_n) for i in trial.incisions] if calibrated else None,  # type: ignore[arg-type]
        profiles_normalised=[list(i.force_normalised) for i in trial.incisions],
        fitted_normalised=(cropped / scale).tolist(),
        fitted_observed=cropped.tolist(),
        fit=outcome.fit.parameters,
        analysis=outcome.analysis,
        evidence=evidence_answers.trial_answers(
            session, reference_row, outcome.analysis["parameters"]
        ),
        standard=standard | {"judged": judged(standard, outcome.analysis["features"])},
        synthetic_force=synthetic["force"],
        reference_features=[list(f) for f in reference.features],
        reference_roles=list(reference.roles),
        reference_labels=list(reference.labels),
        surgeon_ranges=reference.surgeon_ranges(),
        surgeon_drop_every_s=surgeon_drop_interval(reference),
        unstable_incisions=_unstable_incisions(outcome.fit.parameters, cropped / scale),
    )


@dataclass(frozen=True)
class SubjectTrial:
    """One analysed trial of a subject, in the order performed."""

    trial_id: int
    label: str
    attempt: int
    performed_on: date | None
    created_at: datetime  # when it was added: the date a trial without performed_on shows
    calibrated: bool
    features: dict[str, float]
    predictions: dict[str, dict[str, Any]]
    metrics: dict[str, float]
    profiles_normalised: list[list[float]]


def proficiency(
    labels: Sequence[str],
    values: Sequence[float],
    mark: SurgeonRange,
    name: str,
    entry: dict[str, Any],
) -> dict[str, Any]:
    """Proficient once two consecutive trials meet the site's proficiency standard of the
    feature (``entry``, :func:`proficiency_standard`; the LapSim rule of two in a row). Where
    the standard cannot be set yet there is no verdict: the sentence says why and how many
    trials fall inside the surgeons' range, which describes their trials and sets no standard.

    Returns the per-trial inside-the-range flags, ``meets`` (per trial; None where the standard
    is not set), whether and since which trial the subject is proficient, a sentence, and the
    range with its statement (shown once above the sentences).
    """
    inside = [mark.contains(v) for v in values]
    base = {"inside": inside, "range": mark.to_dict(), "standard_set": bool(entry["set"])}
    if not entry["set"]:
        why = entry["reason"].split(": ", 1)[-1].removeprefix("it ")
        return base | {
            "meets": [None] * len(values),
            "proficient": False,
            "since": None,
            "sentence": (
                f"Proficiency on {name} cannot be judged yet: the site's proficiency standard "
                f"{why}. "
                f"{sum(inside)} of {len(inside)} trials lie inside the surgeons' range, which "
                "describes their trials and is no standard."
            ),
        }
    met = [bool(meets(entry, v)) for v in values]
    since = next((labels[i] for i in range(1, len(met)) if met[i - 1] and met[i]), None)
    if since is not None:
        sentence = (
            f"Proficient on {name} since trial {since} (two consecutive trials meeting the "
            "site's proficiency standard)."
        )
    else:
        sentence = (
            f"Not yet proficient on {name}: {sum(met)} of {len(met)} trials meet the site's "
            "proficiency standard; proficiency needs two consecutive ones."
        )
    return (
        base
        | {"meets": met, "proficient": since is not None, "since": since}
        | {"sentence": sentence}
    )


@dataclass(frozen=True)
class SubjectReport:
    """A subject's analysed trials with the reference surgeons' ranges (``surgeon_range``).

    ``score_predictors`` names, per expert (and the consensus), the pre-specified predictor drawn
    on the learning curve, only where the reference's stored evidence calls it reliable;
    ``score_evidence`` the evidence's state and the sentence for each target not drawn;
    ``skipped`` lists trials that could not be analysed.
    """

    subject_id: int
    code: str
    role: str
    dt: float
    reference_version: str  # the active version every trial shown is projected on
    reference_name: str
    trials: list[SubjectTrial]
    feature_benchmarks: dict[str, SurgeonRange]
    score_predictors: dict[str, dict[str, Any]]
    score_benchmarks: dict[str, SurgeonRange]
    score_evidence: dict[str, Any] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    proficiency: dict[str, dict[str, Any]] = field(default_factory=dict)


def _score_predictors(stored: dict[str, Any] | None) -> dict[str, dict[str, Any]]:
    """The pre-specified predictor of each target the stored evidence calls reliable
    (Holm-corrected permutation p below 0.05); the others predict nothing worth a curve."""
    if stored is None:
        return {}
    spec = stored["prespecified"]
    return {
        target: {
            "method": spec["family"],
            "space": list(spec["features"]),
            "predictor": f"{spec['family']}({', '.join(spec['features'])})",
            "held_out_mae": record["held_out_mae"],
            "baseline_mae": record["baseline_mae"],
            "permutation_p_holm": record["permutation_p_holm"],
        }
        for target, record in stored["targets"].items()
        if record["reliable"]
    }


def _capital(sentence: str) -> str:
    return sentence[:1].upper() + sentence[1:]


def _score_statements(state: dict[str, Any]) -> dict[str, Any]:
    """What the page says about the score curves: the evidence's state and, per target not
    drawn, the plain-words sentence with its p."""
    stored = state["evidence"]
    statements = (
        {}
        if stored is None
        else {
            target: f"{_capital(not_reliable_sentence(target))} (p = "
            f"{record['permutation_p_holm']:.3f} after Holm's correction)."
            for target, record in stored["targets"].items()
            if not record["reliable"]
        }
    )
    return {"state": state["state"], "message": state["message"], "statements": statements}


def _surgeon_benchmarks(
    reference: ReferenceModel, stored: dict[str, Any] | None, targets: Sequence[str]
) -> tuple[dict[str, SurgeonRange], dict[str, SurgeonRange]]:
    """The surgeons' range of each feature and of each target's predicted score (each surgeon
    trial as the evidence predicted it: by the reference learnt without its subject)."""
    surgeons = [i for i, role in enumerate(reference.roles) if role == SURGEON_ROLE]
    held_out = {} if stored is None else stored["trials"]
    score_marks = {
        target: mark
        for target in targets
        if (
            mark := surgeon_range(
                [held_out[reference.labels[i]]["predictions"][target]["score"] for i in surgeons]
            )
        )
        is not None
    }
    return reference.surgeon_ranges(), score_marks


def subject_report(
    session: Session, principal: Principal, subject_id: int, method: StandardMethod
) -> SubjectReport:
    """Every trial of a subject the caller may see that has a stored fit (the others are listed
    as skipped), in a constant number of queries, judged by the site's proficiency standard
    (``method``); only reads."""
    subject = subjects.get_subject(session, principal, subject_id)
    reference_row = stored.stored_reference(session)
    reference = fitting.reference_of(reference_row)
    rows = session.scalars(
        select(Trial)
        .where(Trial.subject_id == subject.id)
        .options(selectinload(Trial.incisions))
        .order_by(Trial.performed_on.is_(None), Trial.performed_on, Trial.id)
    ).all()
    analyses = stored.stored_analyses(session, [t.id for t in rows], reference_row)
    state = reference_evidence.evidence_state(session, reference_row)
    points, skipped = [], []
    for trial in rows:
        if not trial.incisions:
            skipped.append(f"{trial.label}: no incisions recorded yet")
            continue
        analysis = analyses.get(trial.id)
        if analysis is None:
            skipped.append(f"{trial.label}: {stored.unfitted_reason(trial, reference)}")
            continue
        if (unusable := stored.unusable_reason(analysis)) is not None:
            skipped.append(f"{trial.label}: {unusable}")
            continue
        try:
            profiles, scale = fitting.trial_profiles(trial)
        except InvalidInput as exc:  # a row stored before its rate was checked
            skipped.append(f"{trial.label}: {exc.message}")
            continue
        window = int(reference.fit_settings["window"])
        points.append(
            SubjectTrial(
                trial_id=trial.id,
                label=trial.label,
                attempt=trial.attempt,
                performed_on=trial.performed_on,
                created_at=trial.created_at,
                calibrated=_is_calibrated(trial),
                features=analysis["features"],
                predictions=evidence_answers.answers_on(
                    state, reference_row, analysis["parameters"]
                )["targets"],
                metrics=analysis["metrics"],
                profiles_normalised=(prepare_profiles(profiles, window) / scale).tolist(),
            )
        )
    points.sort(key=lambda p: (p.performed_on is None, p.performed_on or date.min, p.attempt))
    predictors = _score_predictors(state["evidence"])
    feature_marks, score_marks = _surgeon_benchmarks(reference, state["evidence"], predictors)
    labels = [p.label for p in points]
    measures = {
        name: ([p.features[name] for p in points], mark, name.capitalize())
        for name, mark in feature_marks.items()
    }
    standard = proficiency_standard(session, method, reference_row)["features"]
    levels = {
        key: proficiency(labels, values, mark, name, standard[key])
        for key, (values, mark, name) in measures.items()
    }
    return SubjectReport(
        subject_id=subject.id,
        code=subject.code,
        role=subject.role.value,
        dt=float(reference.fit_settings["dt"]),
        reference_version=reference_row.version,
        reference_name=reference_row.name or reference_row.version,
        trials=points,
        feature_benchmarks=feature_marks,
        score_predictors=predictors,
        score_benchmarks=score_marks,
        score_evidence=_score_statements(state),
        skipped=skipped,
        proficiency=levels,
    )


def cohort_report(
    session: Session,
    principal: Principal,
    *,
    cohort_id: int | None,
    date_from: date | None,
    date_to: date | None,
    method: StandardMethod,
    excluded: Exclusion = NONE,
) -> dict[str, Any]:
    """The cohort analytics (``analytics.cohort_analytics``) for instructors and admins only,
    with the site's proficiency standard set by `method` and how many trials meet it.

    Trials without a stored fit are left out and listed under ``skipped`` as "label: reason",
    so one bad recording does not hide the cohort; ``evidence`` is what the active reference's
    stored evidence says force predicts, beside the raters' yardstick.
    """
    principal.require_role(UserRole.ADMIN, UserRole.INSTRUCTOR)
    if date_from and date_to and date_from > date_to:
        raise InvalidInput(f"date_from {date_from} is after date_to {date_to}")
    result = analytics.cohort_analytics(
        session,
        principal,
        cohort_id=cohort_id,
        date_from=date_from,
        date_to=date_to,
        excluded=excluded,
    )
    reference_row = stored.stored_reference(session)
    standard = proficiency_standard(session, method, reference_row)
    meeting = Counter(
        j["name"] for p in result["points"] for j in judged(standard, p["features"]) if j["meets"]
    )
    counts = {name: meeting[name] for name, e in standard["features"].items() if e["set"]}
    return result | {
        "skipped": [f"{s['label']}: {s['reason']}" for s in result["skipped"]],
        "evidence": reference_evidence.evidence_summary(session, reference_row),
        "proficiency_standard": standard | {"meeting": counts},
    }
