"""Fitting trials: the active reference model, a trial's fit, features and predictions.

The reference model (feature axes, cohort positions, score predictors) is built once from the
shipped reference cohort, stored with its version and activated; every later fit is projected on
it, so new data never moves old results. A new reference is an explicit act
(`build_reference_model`), never a side effect.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
from sqlalchemy import select, update
from sqlalchemy.orm import Session

from forceskill import __version__, reference_data
from forceskill.analysis import pipeline
from forceskill.services.accounts import audit
from forceskill.services.assessment import reference_evidence
from forceskill.services.errors import InvalidInput
from forceskill.services.validation import check_finite_tree, check_rate, coordinates_problem
from forceskill.services.xapi import events as xapi_events
from forceskill.storage.models import (
    ModelFit,
    ReferenceModel,
    Trial,
    TrialFeatures,
    TrialStatus,
    User,
)

log = logging.getLogger(__name__)


_LOADED: dict[str, pipeline.ReferenceModel] = {}
SHIPPED_NAME = "Shipped reference (Straizys 2022)"
"""The name reports print for the shipped cohort's reference, the default version."""
# Stored predictions: one answer per expert and the consensus, each with interval and details.
PREDICTIONS_FORMAT = "answers-v2"  # v2: positions say which way the surgeons lie


def reference_of(row: ReferenceModel) -> pipeline.ReferenceModel:
    """The analysis object of a stored reference model, cached per version (immutable)."""
    model = _LOADED.get(row.version)
    if model is None:
        model = _LOADED[row.version] = pipeline.ReferenceModel.from_dict(row.data)
    return model


@cache
def shipped_reference() -> pipeline.ReferenceModel:
    """The reference model of the shipped cohort (deterministic, so computed once a process)."""
    return pipeline.build_reference(reference_data.load_trials())


def build_reference_model(session: Session, actor: User | None) -> ReferenceModel:
    """Fit the shipped reference cohort and store the result as the active reference; a new
    row's evidence is queued as a job (about a second; pages say so until it is stored)."""
    model = shipped_reference()
    _LOADED[model.version] = model
    row = session.scalar(select(ReferenceModel).where(ReferenceModel.version == model.version))
    if row is None:
        row = ReferenceModel(
            version=model.version,
            settings=dict(model.fit_settings),
            data=model.to_dict(),
            code_version=__version__,
            name=SHIPPED_NAME,
            provenance={"source": "shipped"},
        )
        session.add(row)
        session.flush()
        reference_evidence.request_evidence(session, row, None)
    session.execute(update(ReferenceModel).values(is_active=False))
    row.is_active = True
    session.flush()
    audit.record(session, actor, "activate", "reference_model", row.id, version=row.version)
    return row


def active_reference(session: Session) -> ReferenceModel:
    """The active reference model, built from the shipped cohort on first use."""
    row = session.scalar(select(ReferenceModel).where(ReferenceModel.is_active.is_(True)))
    return row if row is not None else build_reference_model(session, None)


def trial_profiles(trial: Trial) -> tuple[np.ndarray, float]:
    """The trial's profiles for fitting and the force that normalises them.

    Calibrated trials give newtons and their reference force (so metrics are in newtons);
    uncalibrated ones give normalised forces and 1.
    """
    if not trial.incisions:
        raise InvalidInput(f"trial {trial.label} has no incisions to fit")
    check_rate(f"trial {trial.label}'s sample_rate_hz", trial.sample_rate_hz)  # older rows
    lengths = {len(i.force_normalised) for i in trial.incisions}
    shortest = min(lengths)
    if trial.calibrated and all(i.force_n is not None for i in trial.incisions):
        rows = [i.force_n[:shortest] for i in trial.incisions]  # type: ignore[index]
        return np.array(rows, dtype=float), trial.reference_force_n
    rows = [i.force_normalised[:shortest] for i in trial.incisions]
    return np.array(rows, dtype=float), 1.0


def profiles_digest(trial: Trial) -> str:
    """A short hash of what a fit of ``trial`` reads (its profiles and their scale): a fit job
    keyed by it is redone when the incisions are replaced, and only then."""
    profiles, scale = trial_profiles(trial)
    digest = hashlib.sha256(np.ascontiguousarray(profiles, dtype="<f8").tobytes())
    digest.update(repr((profiles.shape, float(scale))).encode())
    return digest.hexdigest()[:16]


@dataclass(frozen=True)
class FitOutcome:
    fit: ModelFit
    features: TrialFeatures
    analysis: dict[str, Any]


def fit_trial(session: Session, trial: Trial, actor: User | None = None) -> FitOutcome:
    """Fit `trial` on the active reference, store fit and features, mark it fitted."""
    reference_row = active_reference(session)
    analysis = analyse_trial(trial, reference_of(reference_row))
    return store_fit(session, trial, reference_row, analysis, actor)


def analyse_trial(trial: Trial, reference: pipeline.ReferenceModel) -> pipeline.TrialAnalysis:
    """The pure computation of a fit (no database access: jobs run it outside a transaction)."""
    profiles, scale = trial_profiles(trial)
    try:
        return pipeline.analyse_trial(
            profiles, reference, dt=1.0 / trial.sample_rate_hz, force_scale=scale
        )
    except ValueError as exc:
        raise InvalidInput(f"trial {trial.label} cannot be fitted: {exc}") from None


def store_fit(
    session: Session,
    trial: Trial,
    reference_row: ReferenceModel,
    analysis: pipeline.TrialAnalysis,
    actor: User | None = None,
) -> FitOutcome:
    """Store a computed fit of `trial` on `reference_row` with its features; mark it fitted.

    Every write of a fit comes here, so here a fit holding a NaN or an Infinity, or features
    out of range, is refused (InvalidInput: a fit job fails at once with this reason) and
    nothing is stored, whatever path (upload, import, ingest, re-analysis) led to it. The
    first analysis of a trial writes its xAPI ``completed`` statement in the same transaction."""
    reference = reference_of(reference_row)
    result = analysis.to_dict() | {"reference_name": reference_row.name or reference_row.version}
    fit = analysis.fit
    what = f"trial {trial.label} cannot be stored as fitted: the fit"
    check_finite_tree(what, result | {"log_likelihood": float(fit.loglik)})
    check_rate(f"trial {trial.label}'s sample_rate_hz", trial.sample_rate_hz)
    if (problem := coordinates_problem(result)) is not None:
        raise InvalidInput(f"{what}'s {problem}")
    row = ModelFit(
        trial_id=trial.id,
        settings=dict(reference.fit_settings) | {"dt": 1.0 / trial.sample_rate_hz},
        parameters=result["fit"],
        log_likelihood=float(fit.loglik),
        n_starts=int(fit.n_starts),
        n_best=int(fit.n_best),
        converged=bool(fit.converged),
        degenerate="; ".join(fit.messages) if fit.degenerate else None,
        code_version=__version__,
    )
    session.add(row)
    session.flush()
    features = TrialFeatures(
        model_fit_id=row.id,
        reference_model_id=reference_row.id,
        features={k: v for k, v in result.items() if k not in ("fit", "predictions")},
        predictions={"predictions": result["predictions"], "format": PREDICTIONS_FORMAT},
    )
    session.add(features)
    first_analysis = trial.status is not TrialStatus.FITTED
    trial.status = TrialStatus.FITTED
    session.flush()
    # progression reads stored fits through this package: imported here, not at the top
    from forceskill.services.progression.outcomes import record_outcome

    if first_analysis:  # a re-analysis of a fitted trial is not a new completion
        xapi_events.trial_completed(session, trial, result, reference_row)
    record_outcome(session, trial, row, reference_row, result)  # after: what it completes follows
    audit.record(session, actor, "fit", "trial", trial.id, reference=reference_row.version)
    return FitOutcome(fit=row, features=features, analysis=result)


def latest_fit(session: Session, trial: Trial) -> FitOutcome | None:
    """The newest stored fit of a trial on the active reference, if any."""
    reference_row = active_reference(session)
    pair = session.execute(
        select(ModelFit, TrialFeatures)
        .join(TrialFeatures, TrialFeatures.model_fit_id == ModelFit.id)
        .where(ModelFit.trial_id == trial.id, TrialFeatures.reference_model_id == reference_row.id)
        .order_by(ModelFit.id.desc())
    ).first()
    if pair is None:
        return None
    fit, features = pair
    if features.predictions.get("format") != PREDICTIONS_FORMAT:
        return None  # stored before one answer per expert existed: fit again
    analysis = dict(features.features) | {
        "fit": fit.parameters,
        "predictions": features.predictions["predictions"],
    }
    return FitOutcome(fit=fit, features=features, analysis=analysis)


def ensure_fitted(session: Session, trial: Trial, actor: User | None = None) -> FitOutcome:
    """The stored fit, or a new one when the trial has none on the active reference."""
    outcome = latest_fit(session, trial)
    return outcome if outcome is not None else fit_trial(session, trial, actor)


def fit_unfitted(session: Session, progress: Any = None) -> int:
    """Fit every complete trial without a fit (used by the demo); returns how many."""
    trials = list(session.scalars(select(Trial).where(Trial.status == TrialStatus.COMPLETE)))
    for number, trial in enumerate(trials, start=1):
        try:
            fit_trial(session, trial)
        except InvalidInput as exc:
            log.warning("%s", exc.message)
        if progress is not None:
            progress(number, len(trials), trial.label)
    return len(trials)
