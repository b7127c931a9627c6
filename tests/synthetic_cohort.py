"""Synthetic fitted trials for the scale tests and `benchmarks/scale.py`, bulk-inserted.

The 18 reference trials are fitted once per process; each synthetic trial copies one of them
(its first `INCISIONS` incisions cropped to the 120-sample window, its stored fit) with its
features, components and parameters jittered and its experts' scores perturbed, so cohort
analytics see a spread of points. Rows go in with a few multi-row INSERTs (RETURNING the ids),
about a second per thousand trials, on SQLite and PostgreSQL alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import date, timedelta
from functools import cache
from typing import Any

import numpy as np
from sqlalchemy import insert, select
from sqlalchemy.orm import Session

from forceskill import __version__, reference_data
from forceskill.analysis import pipeline
from forceskill.services.assessment import fitting
from forceskill.services.catalog.trials import excision_of, side_of
from forceskill.storage.models import (
    Cohort,
    CohortInstructor,
    Expert,
    Incision,
    ModelFit,
    Rating,
    Subject,
    SubjectRole,
    Trial,
    TrialFeatures,
    TrialStatus,
)

INCISIONS = 4  # incisions stored per synthetic trial (the window of each: 120 samples)
WINDOW = 120
TRIALS_PER_SUBJECT = 50
BATCH = 2000  # rows per INSERT statement
FIRST_DAY = date(2025, 1, 1)


@dataclass(frozen=True)
class Template:
    """One fitted reference trial that synthetic trials copy."""

    role: str
    profiles: list[list[float]]
    scores: dict[str, float]
    analysis: dict[str, Any]
    loglik: float
    n_starts: int
    n_best: int
    converged: bool


@dataclass(frozen=True)
class SyntheticCohort:
    """What `add_synthetic_cohort` stored: the cohort and its trials, in insertion order."""

    cohort_id: int
    trial_ids: list[int]


@cache
def templates() -> tuple[Template, ...]:
    """The reference trials fitted on the shipped reference (deterministic; once a process)."""
    reference = fitting.shipped_reference()
    result = []
    for trial in reference_data.load_trials():
        analysis = pipeline.analyse_trial(
            trial.profiles, reference, dt=1.0 / reference_data.SAMPLE_RATE_HZ, force_scale=1.0
        )
        result.append(
            Template(
                role=trial.role,
                profiles=np.round(trial.profiles[:INCISIONS, :WINDOW], 5).tolist(),
                scores={e: float(s) for e, s in trial.scores.items() if s is not None},
                analysis=analysis.to_dict(),
                loglik=float(analysis.fit.loglik),
                n_starts=int(analysis.fit.n_starts),
                n_best=int(analysis.fit.n_best),
                converged=bool(analysis.fit.converged),
            )
        )
    return tuple(result)


def _jitter(values: dict[str, float], rng: np.random.Generator, scale: float) -> dict[str, float]:
    """The values with seeded Gaussian noise of sd `scale` added."""
    return {k: float(v) + scale * float(rng.normal()) for k, v in values.items()}


def _insert(session: Session, model: Any, rows: list[dict[str, Any]]) -> list[int]:
    """Insert `rows` in batches, returning their ids in order."""
    ids: list[int] = []
    for start in range(0, len(rows), BATCH):
        stmt = insert(model).returning(model.id, sort_by_parameter_order=True)
        ids += list(session.scalars(stmt, rows[start : start + BATCH]))
    return ids


def _experts(session: Session, codes: set[str]) -> dict[str, int]:
    """Expert code -> id, creating the experts not stored yet."""
    known = {e.code: e.id for e in session.scalars(select(Expert).where(Expert.code.in_(codes)))}
    for code in sorted(codes - set(known)):
        expert = Expert(code=code, name=f"Expert {code}")
        session.add(expert)
        session.flush()
        known[code] = expert.id
    return known


def add_synthetic_cohort(
    session: Session,
    n_trials: int,
    *,
    name: str = "Synthetic cohort",
    instructor_id: int | None = None,
    seed: int = 0,
) -> SyntheticCohort:
    """Store a cohort of `n_trials` fitted, rated trials on the active reference (flushed).

    Subjects hold `TRIALS_PER_SUBJECT` trials each; a subject is a surgeon or a student, and its
    trials copy reference trials of that role.
    """
    reference_row = fitting.active_reference(session)
    rng = np.random.default_rng(seed)
    cohort = Cohort(name=name, description="synthetic fitted trials (scale tests)")
    session.add(cohort)
    session.flush()
    if instructor_id is not None:
        session.add(CohortInstructor(cohort_id=cohort.id, user_id=instructor_id))
    pool = templates()
    by_role = {r: [t for t in pool if t.role == r] for r in ("student", "surgeon")}
    n_subjects = -(-n_trials // TRIALS_PER_SUBJECT)
    prefix = f"SYN{cohort.id}"
    roles = ["surgeon" if k % 5 == 4 else "student" for k in range(n_subjects)]
    subject_ids = _insert(
        session,
        Subject,
        [
            {"code": f"{prefix}-S{k:05d}", "cohort_id": cohort.id, "role": SubjectRole(roles[k])}
            for k in range(n_subjects)
        ],
    )
    chosen = []
    for i in range(n_trials):
        group = by_role[roles[i // TRIALS_PER_SUBJECT]]
        chosen.append(group[int(rng.integers(len(group)))])
    trial_ids = _insert(
        session,
        Trial,
        [
            {
                "label": f"{prefix}-T{i:06d}",
                "subject_id": subject_ids[i // TRIALS_PER_SUBJECT],
                "attempt": i % TRIALS_PER_SUBJECT + 1,
                "performed_on": FIRST_DAY + timedelta(days=i % 365),
                "status": TrialStatus.FITTED,
                "sample_rate_hz": reference_data.SAMPLE_RATE_HZ,
                "reference_force_n": 10.0,
                "calibrated": False,
                "notes": "",
            }
            for i in range(n_trials)
        ],
    )
    _insert(
        session,
        Incision,
        [
            {
                "trial_id": trial_id,
                "index": index,
                "excision_number": excision_of(index),
                "side": side_of(index),
                "sample_rate_hz": reference_data.SAMPLE_RATE_HZ,
                "force_n": None,
                "force_normalised": profile,
            }
            for trial_id, template in zip(trial_ids, chosen, strict=True)
            for index, profile in enumerate(template.profiles, start=1)
        ],
    )
    settings = dict(reference_row.settings) | {"dt": 1.0 / reference_data.SAMPLE_RATE_HZ}
    fit_ids = _insert(
        session,
        ModelFit,
        [
            {
                "trial_id": trial_id,
                "settings": settings,
                "parameters": template.analysis["fit"],
                "log_likelihood": template.loglik,
                "n_starts": template.n_starts,
                "n_best": template.n_best,
                "converged": template.converged,
                "degenerate": None,
                "code_version": __version__,
            }
            for trial_id, template in zip(trial_ids, chosen, strict=True)
        ],
    )
    features_rows = []
    for fit_id, template in zip(fit_ids, chosen, strict=True):
        analysis = template.analysis
        stored = {k: v for k, v in analysis.items() if k not in ("fit", "predictions")}
        stored |= {
            "parameters": _jitter(analysis["parameters"], rng, 0.02),
            "principal_components": _jitter(analysis["principal_components"], rng, 0.15),
            "features": _jitter(analysis["features"], rng, 0.15),
        }
        features_rows.append(
            {
                "model_fit_id": fit_id,
                "reference_model_id": reference_row.id,
                "features": stored,
                "predictions": {
                    "predictions": analysis["predictions"],
                    "format": fitting.PREDICTIONS_FORMAT,
                },
            }
        )
    _insert(session, TrialFeatures, features_rows)
    experts = _experts(session, {e for t in pool for e in t.scores})
    ratings = [
        {
            "expert_id": experts[code],
            "trial_id": trial_id,
            "score": float(np.clip(np.round(score + 0.4 * rng.normal()), 0.0, 3.0)),
            "scale_min": 0.0,
            "scale_max": 3.0,
            "comment": "",
        }
        for trial_id, template in zip(trial_ids, chosen, strict=True)
        for code, score in sorted(template.scores.items())
    ]
    if ratings:
        _insert(session, Rating, ratings)
    session.flush()
    return SyntheticCohort(cohort_id=cohort.id, trial_ids=trial_ids)
