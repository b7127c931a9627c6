"""Stored results read without writing: the active reference and the trials' latest fits.

Reads (GET routes, reports) use these instead of fitting on demand, so they stay read
transactions: a trial without a stored fit on the active reference is a 409 ``fit_needed``
naming the POST that computes it, and the cohort and subject reports list such trials as
skipped. Many trials' fits load in one query, whatever their number.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from sqlalchemy import ColumnElement, Row, Select, case, func, select, true
from sqlalchemy.orm import Session, selectinload

from forceskill.analysis.force_model import InvalidProfilesError, prepare_profiles
from forceskill.analysis.pipeline import ReferenceModel as Reference
from forceskill.services.assessment.fitting import (
    PREDICTIONS_FORMAT,
    FitOutcome,
    reference_of,
    trial_profiles,
)
from forceskill.services.errors import Conflict, InvalidInput
from forceskill.services.validation import (
    COORDINATE_NAMES,
    MAX_ABS_FEATURE,
    coordinates_problem,
    non_finite_at,
)
from forceskill.storage.models import ModelFit, ReferenceModel, Trial, TrialFeatures

NOT_FITTED = "not fitted yet"
"""The reason a report gives for a trial without a stored fit whose data look fittable."""
UNREADABLE = (
    "its stored fit is not valid JSON (a NaN or an Infinity stored before fits were checked); "
    "upload its incisions again to fit it anew"
)
"""The reason a cohort view gives for a trial whose stored features SQLite cannot parse."""
EXPLAINED_AT_MOST = 100  # skipped trials of a cohort whose reason is worked out; others NOT_FITTED


class FitNeeded(Conflict):
    """The result asked for has not been computed yet; the message names how to compute it."""

    code = "fit_needed"


class FitUnusable(Conflict):
    """The stored fit holds a number that is not finite (stored before fits were checked)."""

    code = "fit_unusable"


def stored_reference(session: Session) -> ReferenceModel:
    """The active reference model row; FitNeeded while none has been built."""
    row = session.scalar(select(ReferenceModel).where(ReferenceModel.is_active.is_(True)))
    if row is None:
        raise FitNeeded(
            "no reference model is active yet: fitting a trial "
            "(POST /api/v1/trials/{id}/fit) or `forceskill demo` builds it"
        )
    return row


def analysis_of(fit: ModelFit | None, features: TrialFeatures) -> dict[str, Any] | None:
    """The analysis dict of a stored fit and its features; None for an outdated format.

    `fit` may be None when only the features are needed (cohorts): ``fit`` is then absent.
    """
    if features.predictions.get("format") != PREDICTIONS_FORMAT:
        return None
    analysis = dict(features.features) | {"predictions": features.predictions["predictions"]}
    return analysis | {"fit": fit.parameters} if fit is not None else analysis


def stored_fit(
    session: Session, trial: Trial, reference: ReferenceModel | None = None
) -> FitOutcome:
    """The newest stored fit of `trial` on the active reference (one query), or FitNeeded."""
    reference = reference if reference is not None else stored_reference(session)
    pair = session.execute(
        select(ModelFit, TrialFeatures)
        .join(TrialFeatures, TrialFeatures.model_fit_id == ModelFit.id)
        .where(ModelFit.trial_id == trial.id, TrialFeatures.reference_model_id == reference.id)
        .order_by(ModelFit.id.desc())
        .limit(1)
    ).first()
    analysis = analysis_of(pair[0], pair[1]) if pair is not None else None
    if pair is None or analysis is None:
        raise _fit_needed(session, trial, reference)
    if (reason := unusable_reason(analysis)) is not None:
        raise FitUnusable(
            f"trial {trial.label}: {reason}; upload its incisions again to fit it anew",
            details={"trial_id": trial.id},
        )
    return FitOutcome(fit=pair[0], features=pair[1], analysis=analysis)


def _earlier_analysis(
    session: Session, trial: Trial, reference: ReferenceModel | None
) -> Row[tuple[str, str]] | None:
    """(version, name) of the newest other reference `trial` was analysed on, or None."""
    query = (
        select(ReferenceModel.version, ReferenceModel.name)
        .join(TrialFeatures, TrialFeatures.reference_model_id == ReferenceModel.id)
        .join(ModelFit, TrialFeatures.model_fit_id == ModelFit.id)
        .where(ModelFit.trial_id == trial.id)
        .order_by(ModelFit.id.desc())
        .limit(1)
    )
    if reference is not None:
        query = query.where(ReferenceModel.id != reference.id)
    return session.execute(query).first()


def _fit_needed(session: Session, trial: Trial, reference: ReferenceModel) -> FitNeeded:
    """FitNeeded for `trial` on `reference`, naming the version it was last analysed on, if
    any: moving analysed trials to a new version is the admin's audited re-analysis batch, so
    a page offers to fit only a trial that was never analysed."""
    earlier = _earlier_analysis(session, trial, reference)
    details: dict[str, Any] = {"trial_id": trial.id, "reference_version": reference.version}
    if earlier is None:
        return FitNeeded(
            f"trial {trial.label} has no fit on reference {reference.version} yet: "
            f"POST /api/v1/trials/{trial.id}/fit computes it",
            details=details,
        )
    details["analysed_on"] = {"version": earlier.version, "name": earlier.name}
    return FitNeeded(
        f"trial {trial.label} was analysed on reference {earlier.name or earlier.version}, "
        f"not on the active reference {reference.name or reference.version}: an admin "
        "re-analyses trials against the active reference (Admin, Reference versions), or "
        f"POST /api/v1/trials/{trial.id}/fit fits this one",
        details=details,
    )


def fit_state(session: Session, trial: Trial) -> dict[str, Any]:
    """Whether `trial` is analysed on the active reference: ``fitted``, ``analysed_on_other``
    (naming that version) or ``not_fitted``; pages ask this before a report instead of taking a
    409 as their normal path."""
    reference = session.scalar(select(ReferenceModel).where(ReferenceModel.is_active.is_(True)))
    state: dict[str, Any] = {
        "trial_id": trial.id,
        "reference_version": reference.version if reference else None,
        "reference_name": reference.name if reference else None,
        "analysed_on": None,
    }
    if reference is not None:
        try:
            stored_fit(session, trial, reference)
            return state | {"state": "fitted"}
        except FitNeeded:
            pass
    earlier = _earlier_analysis(session, trial, reference)
    if earlier is None:
        return state | {"state": "not_fitted"}
    analysed_on = {"version": earlier.version, "name": earlier.name}
    return state | {"state": "analysed_on_other", "analysed_on": analysed_on}


def stored_analyses(
    session: Session, trial_ids: Select[Any] | Iterable[int], reference: ReferenceModel
) -> dict[int, dict[str, Any]]:
    """Trial id -> analysis (without ``fit``) of each trial's newest fit on `reference`.

    `trial_ids` is a select of trial ids (or the ids): one query for any number of trials;
    trials without a current fit are absent.
    """
    ids = trial_ids if isinstance(trial_ids, Select) else list(trial_ids)
    newest = (
        select(func.max(ModelFit.id).label("fit_id"))
        .join(TrialFeatures, TrialFeatures.model_fit_id == ModelFit.id)
        .where(TrialFeatures.reference_model_id == reference.id, ModelFit.trial_id.in_(ids))
        .group_by(ModelFit.trial_id)
    )
    rows = session.execute(
        select(ModelFit.trial_id, TrialFeatures)
        .join(TrialFeatures, TrialFeatures.model_fit_id == ModelFit.id)
        .where(ModelFit.id.in_(newest), TrialFeatures.reference_model_id == reference.id)
    )
    return {
        trial_id: analysis
        for trial_id, features in rows
        if (analysis := analysis_of(None, features)) is not None
    }


COORDINATES = ("parameters", "principal_components", "features")
"""The parts of a stored analysis a cohort view needs (of a few kB of stored features)."""


def unusable_reason(analysis: dict[str, Any]) -> str | None:
    """Why a stored analysis cannot be shown (a number that is not finite, or coordinates out
    of range: rows stored before fits were checked), or None. The common case, every number
    a finite float in range, is recognised in one pass (`_plainly_usable`); only the rest is
    searched for what is wrong."""
    if _plainly_usable(analysis):
        return None
    problem = coordinates_problem(analysis)
    if problem is None and (path := non_finite_at(analysis)) is not None:
        problem = f"{path} is not a finite number"
    return f"its stored fit is unusable: {problem}" if problem is not None else None


_NEEDED = {group: frozenset(names) for group, names in COORDINATE_NAMES.items()}
_FLOAT_ONLY = {float}  # the types of a group of plain numbers (`map(type, ...)` runs in C)


def _plainly_usable(analysis: dict[str, Any]) -> bool:
    """True when each coordinate group is a dict of floats holding every name it needs, whose
    sum is finite (so none is NaN or infinite) and whose components and features are within
    +-MAX_ABS_FEATURE: what `coordinates_problem` and `non_finite_at` would both pass. False
    says only "look closer" (an int, a nested value, an overflowing sum)."""
    for group, needed in _NEEDED.items():
        values = analysis.get(group)
        if type(values) is not dict or not needed <= values.keys():
            return False
        numbers = values.values()
        if set(map(type, numbers)) != _FLOAT_ONLY or not math.isfinite(sum(numbers)):
            return False
        if group != "parameters" and max(map(abs, numbers), default=0.0) > MAX_ABS_FEATURE:
            return False
    return len(analysis) == len(_NEEDED)


def _parsable(session: Session) -> ColumnElement[bool]:
    """Whether a row's stored JSON can be read by the database's JSON functions: SQLite's
    fail on a whole query at a NaN or Infinity that older versions stored; PostgreSQL's JSON
    never held one."""
    if session.get_bind().dialect.name != "sqlite":
        return true()
    return func.json_valid(TrialFeatures.features) & func.json_valid(TrialFeatures.predictions)


def stored_coordinates(
    session: Session, trial_ids: Select[Any], reference: ReferenceModel
) -> tuple[dict[int, dict[str, dict[str, float]]], dict[int, str]]:
    """Trial id -> its newest fit's parameters, principal components and features on
    `reference`, for any number of trials in one query that reads only those JSON members;
    and trial id -> why its newest fit cannot be used, for the views to name as skipped."""
    newest = (
        select(func.max(ModelFit.id).label("fit_id"))
        .join(TrialFeatures, TrialFeatures.model_fit_id == ModelFit.id)
        .where(TrialFeatures.reference_model_id == reference.id, ModelFit.trial_id.in_(trial_ids))
        .group_by(ModelFit.trial_id)
    )
    parsable = _parsable(session)
    stored_format = TrialFeatures.predictions["format"].as_string()
    rows = session.execute(
        select(
            ModelFit.trial_id,
            parsable,
            *(case((parsable, TrialFeatures.features[name])) for name in COORDINATES),
        )
        .join(TrialFeatures, TrialFeatures.model_fit_id == ModelFit.id)
        .where(
            ModelFit.id.in_(newest),
            TrialFeatures.reference_model_id == reference.id,
            case((parsable, stored_format), else_=PREDICTIONS_FORMAT) == PREDICTIONS_FORMAT,
        )
    )
    coordinates, unusable = {}, {}
    for trial_id, readable, *values in rows:
        analysis = dict(zip(COORDINATES, values, strict=True))
        reason = unusable_reason(analysis) if readable else UNREADABLE
        if reason is None:
            coordinates[trial_id] = analysis
        else:
            unusable[trial_id] = reason
    return coordinates, unusable


def unfitted_reason(trial: Trial, reference: Reference) -> str:
    """Why a trial has no fit: what keeps its profiles from being fitted (checked on the loaded
    incisions without fitting), else `NOT_FITTED`."""
    try:
        profiles, _ = trial_profiles(trial)
        prepare_profiles(profiles, reference.fit_settings.get("window"))
    except (InvalidInput, InvalidProfilesError) as exc:
        message = exc.message if isinstance(exc, InvalidInput) else str(exc)
        return f"trial {trial.label} cannot be fitted: {message}"
    return NOT_FITTED


def unfitted_reasons(
    session: Session, trial_ids: Iterable[int], reference: ReferenceModel
) -> dict[int, str]:
    """`unfitted_reason` of the first `EXPLAINED_AT_MOST` of `trial_ids` (two queries)."""
    chosen = list(trial_ids)[:EXPLAINED_AT_MOST]
    model = reference_of(reference)
    rows = session.scalars(
        select(Trial).where(Trial.id.in_(chosen)).options(selectinload(Trial.incisions))
    )
    return {trial.id: unfitted_reason(trial, model) for trial in rows}
