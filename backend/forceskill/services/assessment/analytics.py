"""Cohort analytics from stored per-trial rows, pooled subject fits and synthetic profiles.

The cohort analytics read the trials the caller may see, their newest stored fits on the active
reference and their ratings in a constant number of queries, whatever the cohort's size, and
aggregate them without fitting anything: a trial without a stored fit is listed as skipped. The
force-by-score box plots read the incisions of at most `FORCE_SAMPLE_TRIALS` rated trials,
evenly spaced over the rated ones, and say how many they rest on.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import date
from typing import Any

import numpy as np
from sqlalchemy import Select, exists, select
from sqlalchemy.orm import Session

from forceskill.analysis import experts as expert_stats
from forceskill.analysis import metrics, pipeline
from forceskill.analysis.features import PARAMETER_NAMES
from forceskill.analysis.force_model import ForceModelFit, sample_profiles
from forceskill.services.accounts.access import Principal, subject_visibility
from forceskill.services.assessment.fitting import (
    active_reference,
    ensure_fitted,
    reference_of,
    trial_profiles,
)
from forceskill.services.assessment.score_exclusions import NONE, Exclusion, without_excluded
from forceskill.services.assessment.stored import (
    NOT_FITTED,
    stored_coordinates,
    stored_reference,
    unfitted_reasons,
)
from forceskill.services.catalog.subjects import get_subject
from forceskill.services.errors import InvalidInput
from forceskill.services.validation import finite
from forceskill.storage.models import Expert, Incision, Rating, Subject, Trial, User

FIG_WINDOW = 120
FORCE_SAMPLE_TRIALS = 300  # rated trials whose force samples the box plots read, at most

Scores = dict[int, dict[str, float | None]]


def cohort_selection(
    principal: Principal,
    *,
    cohort_id: int | None,
    date_from: date | None,
    date_to: date | None,
) -> Select[tuple[int]]:
    """The ids of the trials with incisions the caller may see, in the chosen cohort and dates."""
    stmt = (
        select(Trial.id)
        .join(Subject, Subject.id == Trial.subject_id)
        .where(subject_visibility(principal), exists().where(Incision.trial_id == Trial.id))
    )
    if cohort_id is not None:
        stmt = stmt.where(Subject.cohort_id == cohort_id)
    if date_from is not None:
        stmt = stmt.where(Trial.performed_on >= date_from)
    if date_to is not None:
        stmt = stmt.where(Trial.performed_on <= date_to)
    return stmt


def analysable(
    session: Session, trials: Sequence[Trial], actor: User | None = None
) -> tuple[list[tuple[Trial, dict[str, Any]]], list[dict[str, Any]]]:
    """The trials that can be fitted, with their analysis (fitted here where needed, so for
    write paths only), and the others with the reason; one unfittable trial is never fatal."""
    fitted, skipped = [], []
    for trial in trials:
        try:
            fitted.append((trial, ensure_fitted(session, trial, actor).analysis))
        except InvalidInput as exc:
            skipped.append({"trial_id": trial.id, "label": trial.label, "reason": exc.message})
    return fitted, skipped


def _ratings(session: Session, ids: Select[tuple[int]]) -> Scores:
    """Trial id -> expert code -> score, for every rating of the selected trials (one query)."""
    scores: Scores = {}
    rows = session.execute(
        select(Rating.trial_id, Expert.code, Rating.score)
        .join(Expert, Expert.id == Rating.expert_id)
        .where(Rating.trial_id.in_(ids))
        .order_by(Rating.trial_id, Expert.code)
    )
    for trial_id, code, score in rows:
        scores.setdefault(trial_id, {})[code] = score
    return scores


def _complete_table(
    scores: Sequence[dict[str, float | None]],
) -> tuple[list[str], list[list[float]]]:
    """The experts and the trials all of them rated, as the complete table holding the most
    ratings: experts are left out fewest-rated first (ties by code) while that keeps more
    ratings (of three trials or more where any has), so a new rater of a few trials does not
    shrink the agreement of the others to those trials (ties keep more experts)."""
    codes = sorted({e for s in scores for e in s})
    rated = np.array(
        [[np.nan if (v := s.get(e)) is None else v for e in codes] for s in scores], dtype=float
    ).reshape(len(scores), len(codes))  # one pass over the ratings; the subsets are array work
    counts = dict(zip(codes, (~np.isnan(rated)).sum(axis=0).tolist(), strict=True))
    ranked = sorted(codes, key=lambda e: (-counts[e], e))
    best: tuple[list[str], list[list[float]]] = (codes, [])
    for k in range(len(ranked), 1, -1):
        experts = sorted(ranked[:k])
        columns = rated[:, [codes.index(e) for e in experts]]
        table = columns[~np.isnan(columns).any(axis=1)].tolist()
        if (len(table) >= 3, len(table) * k) > (len(best[1]) >= 3, len(best[1]) * len(best[0])):
            best = (experts, table)
    return best


def _agreement(scores: Sequence[dict[str, float | None]]) -> dict[str, Any]:
    """Intraclass correlations of the trials a set of experts all rated (``_complete_table``;
    the message says when too few)."""
    experts, table = _complete_table(scores)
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
    """Per expert with four or more rated trials: Spearman rho of each parameter and feature.

    Each quantity is read off the points once, as an array over every point, and each
    expert's rated trials are picked from it, so the cost is one pass plus array work."""
    experts = sorted({e for p in points for e, s in p["scores"].items() if s is not None})
    columns: dict[tuple[str, str], np.ndarray] = {}

    def column(group: str, name: str) -> np.ndarray:
        if (group, name) not in columns:
            columns[group, name] = np.array([p[group][name] for p in points], dtype=float)
        return columns[group, name]

    table = {}
    for expert in experts:
        scores = np.array(
            [np.nan if (s := p["scores"].get(expert)) is None else s for p in points], dtype=float
        )
        rated = np.flatnonzero(~np.isnan(scores))
        if rated.size < 4:
            continue
        first = points[int(rated[0])]
        quantities = {name: column("parameters", name)[rated] for name in PARAMETER_NAMES} | {
            name: column("features", name)[rated] for name in first["features"]
        }
        rows = metrics.spearman_table(quantities, scores[rated])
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


def _force_windows(session: Session, trial_ids: Sequence[int]) -> dict[int, np.ndarray]:
    """Trial id -> the first `FIG_WINDOW` normalised samples of each incision, concatenated
    (finite ones only: a sample stored before uploads were checked is left out). A window of
    floats is filtered as an array; any other (a stored null, a string) sample by sample."""
    windows: dict[int, list[np.ndarray]] = {trial_id: [] for trial_id in trial_ids}
    rows = session.execute(
        select(Incision.trial_id, Incision.force_normalised)
        .where(Incision.trial_id.in_(list(trial_ids)))
        .order_by(Incision.trial_id, Incision.index)
    )
    for trial_id, force in rows:
        window = force[:FIG_WINDOW]
        if all(type(v) is float for v in window):
            samples = np.array(window, dtype=float)
            windows[trial_id].append(samples[np.isfinite(samples)])
        else:
            kept = [v for v in window if finite(v) is not None]
            windows[trial_id].append(np.array(kept, dtype=float))
    return {
        trial_id: np.concatenate(parts) if parts else np.empty(0)
        for trial_id, parts in windows.items()
    }


def evenly_spaced(items: Sequence[int], at_most: int) -> list[int]:
    """At most `at_most` of `items`, evenly spaced over them (all of them when few enough)."""
    if len(items) <= at_most:
        return list(items)
    return [items[i] for i in np.linspace(0, len(items) - 1, at_most).round().astype(int)]


def _force_samples_by_score(
    session: Session, trial_ids: Sequence[int], scores: Scores
) -> dict[str, Any]:
    """Per expert: normalised force samples grouped by score, and the group tests (Fig. 5.8),
    from at most `FORCE_SAMPLE_TRIALS` rated trials (``n_trials`` of ``n_rated``)."""
    rated = [t for t in trial_ids if any(s is not None for s in scores.get(t, {}).values())]
    chosen = evenly_spaced(rated, FORCE_SAMPLE_TRIALS)
    windows = _force_windows(session, chosen)
    result: dict[str, Any] = {}
    for expert in sorted({e for t in trial_ids for e in scores.get(t, {})}):
        graded = [(t, s) for t in chosen if (s := scores[t].get(expert)) is not None]
        values = np.concatenate([windows[t] for t, _ in graded] or [np.empty(0)])
        groups = np.repeat(
            np.array([s for _, s in graded], dtype=float), [windows[t].size for t, _ in graded]
        )
        summary: dict[str, dict[str, float]] = {}
        for score in np.unique(groups):
            picked = values[groups == score]
            q1, median, q3 = np.percentile(picked, [25, 50, 75])
            summary[f"{score:g}"] = {
                "n": int(picked.size),
                "mean": float(picked.mean()),
                "q1": float(q1),
                "median": float(median),
                "q3": float(q3),
            }
        try:
            tests = metrics.group_tests(values, groups).to_dict()
        except metrics.InsufficientGroupsError as exc:
            tests = {"message": str(exc)}
        n_rated = sum(1 for t in rated if scores[t].get(expert) is not None)
        result[expert] = {
            "by_score": summary,
            "tests": tests,
            "n_trials": len(graded),
            "n_rated": n_rated,
        }
    return result


def cohort_analytics(
    session: Session,
    principal: Principal,
    *,
    cohort_id: int | None = None,
    date_from: date | None = None,
    date_to: date | None = None,
    excluded: Exclusion = NONE,
) -> dict[str, Any]:
    """Everything the cohort view shows, from the stored fits of the trials the caller may see;
    trials without one are listed under ``skipped`` (trial id, label, reason). Only reads.
    The ``excluded`` (expert, subject) ratings are left out of every score-based result."""
    reference_row = stored_reference(session)
    reference = reference_of(reference_row)
    ids = cohort_selection(principal, cohort_id=cohort_id, date_from=date_from, date_to=date_to)
    trials = session.execute(
        select(Trial.id, Trial.label, Trial.performed_on, Subject.code, Subject.role)
        .join(Subject, Subject.id == Trial.subject_id)
        .where(Trial.id.in_(ids))
        .order_by(Trial.performed_on.is_(None), Trial.performed_on, Trial.id)
    ).all()
    analyses, unusable = stored_coordinates(session, ids, reference_row)
    scores = without_excluded(_ratings(session, ids), {t[0]: t[3] for t in trials}, excluded)
    points, skipped = [], []
    for trial_id, label, performed_on, subject, role in trials:
        analysis = analyses.get(trial_id)
        if trial_id in unusable:
            skipped.append({"trial_id": trial_id, "label": label, "reason": unusable[trial_id]})
            continue
        if analysis is None:
            skipped.append({"trial_id": trial_id, "label": label, "reason": NOT_FITTED})
            continue
        points.append(
            {
                "trial_id": trial_id,
                "label": label,
                "subject": subject,
                "role": role.value,
                "performed_on": performed_on.isoformat() if performed_on else None,
                "parameters": analysis["parameters"],
                "principal_components": analysis["principal_components"],
                "features": analysis["features"],
                "scores": scores.get(trial_id, {}),
            }
        )
    unfitted = [s["trial_id"] for s in skipped if s["trial_id"] not in unusable]
    reasons = unfitted_reasons(session, unfitted, reference_row)
    for entry in skipped:
        entry["reason"] = unusable.get(entry["trial_id"]) or reasons.get(
            entry["trial_id"], NOT_FITTED
        )
    analysed = [p["trial_id"] for p in points]
    predictors = [p.to_dict() for predictors in reference.predictors.values() for p in predictors]
    return {
        "reference_version": reference_row.version,
        "points": points,
        "agreement": _agreement([p["scores"] for p in points])
        | {"excluded": sorted(list(pair) for pair in excluded)},
        "correlations": _correlations(points),
        "force_by_score": _force_samples_by_score(session, analysed, scores),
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
    trial: Trial, fit_parameters: dict[str, Any], n_profiles: int, random_state: int
) -> dict[str, Any]:
    """Synthetic velocity, displacement and force profiles from a trial's stored fit (Fig. 5.4d)."""
    fit = ForceModelFit.from_dict(fit_parameters)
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
