"""Cohort analytics and pooled subject fits built from stored trials, fits and ratings."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import date
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from forceskill.analysis import experts as expert_stats
from forceskill.analysis import metrics, pipeline
from forceskill.analysis.features import PARAMETER_NAMES
from forceskill.analysis.force_model import ForceModelFit, sample_profiles
from forceskill.services.accounts.access import Principal
from forceskill.services.assessment.fitting import (
    active_reference,
    ensure_fitted,
    reference_of,
    trial_profiles,
)
from forceskill.services.catalog.subjects import get_subject
from forceskill.services.catalog.trials import list_trials
from forceskill.services.errors import InvalidInput
from forceskill.storage.models import Trial, User

FIG_WINDOW = 120


def _scores(trial: Trial) -> dict[str, float | None]:
    return {r.expert.code: r.score for r in trial.ratings}


def cohort_trials(
    session: Session,
    principal: Principal,
    *,
    cohort_id: int | None,
    date_from: date | None,
    date_to: date | None,
) -> list[Trial]:
    page = list_trials(
        session,
        principal,
        cohort_id=cohort_id,
        date_from=date_from,
        date_to=date_to,
        page_size=10**6,
    )
    return [t for t in page.items if t.incisions]


def analysable(
    session: Session, trials: Sequence[Trial], actor: User | None = None
) -> tuple[list[tuple[Trial, dict[str, Any]]], list[dict[str, Any]]]:
    """The trials that can be fitted, with their analysis, and the others with the reason.

    One unfittable trial (too few samples, one incision) is listed, never fatal to a cohort or
    a subject. `actor` is recorded on fits made here.
    """
    fitted, skipped = [], []
    for trial in trials:
        try:
            fitted.append((trial, ensure_fitted(session, trial, actor).analysis))
        except InvalidInput as exc:
            skipped.append({"trial_id": trial.id, "label": trial.label, "reason": exc.message})
    return fitted, skipped


def cohort_points(fitted: Sequence[tuple[Trial, dict[str, Any]]]) -> list[dict[str, Any]]:
    """One point per fitted trial: parameters, principal components, features and scores."""
    return [
        {
            "trial_id": trial.id,
            "label": trial.label,
            "subject": trial.subject.code,
            "role": trial.subject.role.value,
            "performed_on": trial.performed_on.isoformat() if trial.performed_on else None,
            "parameters": analysis["parameters"],
            "principal_components": analysis["principal_components"],
            "features": analysis["features"],
            "scores": _scores(trial),
        }
        for trial, analysis in fitted
    ]


def _agreement(trials: Sequence[Trial]) -> dict[str, Any]:
    experts = sorted({r.expert.code for t in trials for r in t.ratings})
    table = [
        [s[e] for e in experts]
        for t in trials
        if (s := _scores(t)) and all(s.get(e) is not None for e in experts)
    ]
    if len(experts) < 2 or len(table) < 3:
        return {"experts": experts, "n_trials": len(table), "icc": [], "message": (
            "agreement needs at least two experts who rated the same three or more trials"
        )}  # fmt: skip
    forms = expert_stats.intraclass_correlations(np.array(table, dtype=float))
    return {
        "experts": experts,
        "n_trials": len(table),
        "icc": [f.to_dict() for f in forms],
        "message": None,
    }


def _correlations(points: Sequence[dict[str, Any]]) -> dict[str, Any]:
    experts = sorted({e for p in points for e, s in p["scores"].items() if s is not None})
    table = {}
    for expert in experts:
        rated = [p for p in points if p["scores"].get(expert) is not None]
        if len(rated) < 4:
            continue
        quantities = {name: [p["parameters"][name] for p in rated] for name in PARAMETER_NAMES} | {
            name: [p["features"][name] for p in rated] for name in rated[0]["features"]
        }
        rows = metrics.spearman_table(quantities, [p["scores"][expert] for p in rated])
        table[expert] = [
            {
                "name": r.name,
                "rho": r.rho,
                "p_value": r.p_value,
                "n": r.n,
                "critical_value": r.critical_value,
                "significant": r.significant,
            }
            for r in rows
        ]
    return table


def _force_samples_by_score(trials: Sequence[Trial]) -> dict[str, Any]:
    """Per expert: normalised force samples grouped by score, and the group tests (Fig. 5.8)."""
    result: dict[str, Any] = {}
    experts = sorted({r.expert.code for t in trials for r in t.ratings})
    for expert in experts:
        values: list[float] = []
        groups: list[float] = []
        summary: dict[str, dict[str, float]] = {}
        for trial in trials:
            score = _scores(trial).get(expert)
            if score is None:
                continue
            samples = [f for i in trial.incisions for f in i.force_normalised[:FIG_WINDOW]]
            values += samples
            groups += [score] * len(samples)
        for score in sorted(set(groups)):
            chosen = np.array([v for v, g in zip(values, groups, strict=True) if g == score])
            q1, median, q3 = np.percentile(chosen, [25, 50, 75])
            summary[f"{score:g}"] = {
                "n": int(chosen.size),
                "mean": float(chosen.mean()),
                "q1": float(q1),
                "median": float(median),
                "q3": float(q3),
            }
        try:
            tests = metrics.group_tests(values, groups).to_dict()
        except metrics.InsufficientGroupsError as exc:
            tests = {"message": str(exc)}
        result[expert] = {"by_score": summary, "tests": tests}
    return result


def cohort_analytics(session: Session, trials: Sequence[Trial]) -> dict[str, Any]:
    """Everything the cohort view shows, from the trials the caller may see that can be
    analysed; the others are listed under ``skipped`` (trial id, label, reason)."""
    reference_row = active_reference(session)
    reference = reference_of(reference_row)
    fitted, skipped = analysable(session, trials)
    analysed = [trial for trial, _ in fitted]
    points = cohort_points(fitted)
    predictors = [p.to_dict() for predictors in reference.predictors.values() for p in predictors]
    return {
        "reference_version": reference_row.version,
        "points": points,
        "agreement": _agreement(analysed),
        "correlations": _correlations(points),
        "force_by_score": _force_samples_by_score(analysed),
        "predictors": predictors,
        "skipped": skipped,
    }


def pooled_subject_fit(
    session: Session, principal: Principal, subject_id: int, trial_ids: Sequence[int]
) -> dict[str, Any]:
    """Fit one model to the incisions of several trials of a subject (not stored)."""
    subject = get_subject(session, principal, subject_id)
    chosen = [t for t in subject.trials if t.id in set(trial_ids)]
    missing = sorted(set(trial_ids) - {t.id for t in chosen})
    if missing:
        raise InvalidInput(f"trials {missing} are not trials of subject {subject.code}")
    if not chosen:
        raise InvalidInput("choose at least one trial to pool")
    parts = [trial_profiles(t) for t in chosen]
    if len({scale for _, scale in parts}) != 1 or len({t.sample_rate_hz for t in chosen}) != 1:
        raise InvalidInput("pooled trials must share units and sample rate")
    length = min(p.shape[1] for p, _ in parts)
    profiles = np.vstack([p[:, :length] for p, _ in parts])
    reference = reference_of(active_reference(session))
    try:
        analysis = pipeline.analyse_trial(
            profiles, reference, dt=1.0 / chosen[0].sample_rate_hz, force_scale=parts[0][1]
        )
    except ValueError as exc:
        raise InvalidInput(f"the pooled trials cannot be fitted: {exc}") from None
    return {"subject": subject.code, "trials": [t.label for t in chosen]} | analysis.to_dict()


def synthetic_profiles(
    session: Session, trial: Trial, n_profiles: int, random_state: int
) -> dict[str, Any]:
    """Synthetic velocity, displacement and force profiles from the trial's fit (Fig. 5.4d)."""
    outcome = ensure_fitted(session, trial)
    fit = ForceModelFit.from_dict(outcome.fit.parameters)
    synthetic = sample_profiles(fit, n_profiles, random_state=random_state)
    scale = trial.reference_force_n if trial.calibrated else 1.0
    return {
        "dt": fit.settings["dt"],
        "unit": "newton" if trial.calibrated else "normalised",
        "random_state": random_state,
        "velocity": synthetic.velocity.tolist(),
        "displacement": synthetic.displacement.tolist(),
        "force": (synthetic.force * scale).tolist(),
    }
