"""Pure entry points the services and the CLI call: build a reference, analyse a trial.

:func:`build_reference` fits every reference trial, learns the feature axes
(:mod:`forceskill.analysis.features`), trains each expert's candidate score predictors
(:mod:`forceskill.analysis.experts`) and assesses them by strict, nested leave-one-out with
one headline answer per expert and for the consensus (:mod:`forceskill.analysis.assessment`)
into a frozen, versioned :class:`ReferenceModel`; :func:`reference_from_parameters` does the
learning alone from fitted parameters.
:func:`analyse_trial` fits one new trial and places it on that reference without changing it.
:func:`reference_report` gives, per reference trial, what ``forceskill analyse --reference
--json`` prints. Everything returned has a JSON-safe ``to_dict()``.

Reference trials are any objects with ``label``, ``role``, ``profiles`` and ``scores``
attributes (``scores``: expert letter -> 0-3 or None) and optionally ``subject`` (who cut it:
the unit :mod:`forceskill.analysis.evidence` leaves out), or ``(label, role, profiles, scores)``
tuples. They are sorted by label first, so the result does not depend on their order.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from forceskill.analysis.assessment import (
    DEFAULT_LEVEL,
    ReferenceAssessment,
    assess_reference,
    candidate_name,
    outside_reference,
)
from forceskill.analysis.evidence import score_targets
from forceskill.analysis.experts import (
    CANDIDATES,
    IntraclassCorrelation,
    ScorePrediction,
    ScorePredictor,
    intraclass_correlations,
    train_predictor,
)
from forceskill.analysis.features import (
    FEATURE_NAMES,
    PARAMETER_NAMES,
    FeaturePosition,
    ReferenceSetError,
    ReferenceTransform,
    feature_positions,
    fit_reference_transform,
)
from forceskill.analysis.force_model import (
    ForceModelFit,
    InvalidProfilesError,
    PredictiveCheck,
    fit_force_model,
    predictive_check,
    prepare_profiles,
)
from forceskill.analysis.metrics import ForceMetrics, force_metrics
from forceskill.analysis.surgeon_range import SurgeonRange, surgeon_range

SURGEON_ROLE = "surgeon"
DEFAULT_FIT_SETTINGS: dict[str, Any] = {
    "n_states": 2,
    "window": 120,
    "dt": 1.0 / 30.0,
    "stiffness": 1.0,
    "damping": 0.5,
    "n_starts": 8,
    "n_iter": 1000,
    "tol": 1e-4,
    "screen_iter": 5,
    "screen_margin": 0.03,
    "random_state": 0,
}


@dataclass(frozen=True)
class CohortTrial:
    """A reference trial as the pipeline needs it."""

    label: str
    role: str
    profiles: np.ndarray
    scores: Mapping[str, float | None]
    subject: str | None = None


def _as_cohort_trial(trial: Any) -> CohortTrial:
    if all(hasattr(trial, name) for name in ("label", "role", "profiles", "scores")):
        subject = getattr(trial, "subject", None)
        return CohortTrial(
            trial.label,
            trial.role,
            np.asarray(trial.profiles),
            dict(trial.scores),
            None if subject is None else str(subject),
        )
    label, role, profiles, scores = trial
    return CohortTrial(str(label), str(role), np.asarray(profiles), dict(scores))


def _coordinates(transform: ReferenceTransform, parameters: np.ndarray) -> dict[str, float]:
    """Every named position of a trial: PCs, features and the raw parameters."""
    pcs = transform.project(parameters)
    features = transform.features(parameters)
    coordinates = {f"pc{j + 1}": float(v) for j, v in enumerate(pcs)}
    coordinates |= {name: float(v) for name, v in zip(FEATURE_NAMES, features, strict=True)}
    coordinates |= {name: float(v) for name, v in zip(PARAMETER_NAMES, parameters, strict=True)}
    return coordinates


@dataclass(frozen=True)
class ReferenceModel:
    """The frozen reference: feature axes, the cohort's positions and the score predictors.

    ``subjects`` names who cut each trial (None when the cohort did not say). It groups the
    evidence's leave-subject-out folds only, so it is not part of ``version`` (which hashes
    what the reference learns and stays what it was for every stored reference).
    """

    version: str
    transform: ReferenceTransform
    fit_settings: dict[str, Any]
    labels: tuple[str, ...]
    roles: tuple[str, ...]
    parameters: tuple[tuple[float, ...], ...]
    features: tuple[tuple[float, ...], ...]
    scores: dict[str, tuple[float | None, ...]]
    predictors: dict[str, tuple[ScorePredictor, ...]]
    assessment: ReferenceAssessment
    subjects: tuple[str, ...] | None = None

    def coordinates(self, parameters: np.ndarray) -> dict[str, float]:
        """PCs, features and parameters of a parameter vector, shape (8,)."""
        return _coordinates(self.transform, np.asarray(parameters, dtype=float))

    def positions(self, features: Sequence[float]) -> list[FeaturePosition]:
        """Percentiles and surgeon comparison of a feature vector, shape (6,)."""
        surgeons = np.array([role == SURGEON_ROLE for role in self.roles])
        return feature_positions(features, np.array(self.features), surgeons)

    def surgeon_ranges(self) -> dict[str, SurgeonRange]:
        """Each feature's surgeons' range on this reference (what ``positions`` compares to)."""
        surgeons = np.array([role == SURGEON_ROLE for role in self.roles])
        features = np.asarray(self.features, dtype=float)[surgeons]
        return {
            name: span
            for j, name in enumerate(FEATURE_NAMES)
            if (span := surgeon_range(features[:, j])) is not None
        }

    def predict(self, coordinates: Mapping[str, float]) -> list[ScorePrediction]:
        """Every stored predictor's prediction for a trial's coordinates (the details)."""
        return [p.predict(coordinates) for ps in self.predictors.values() for p in ps]

    def answers(self, coordinates: Mapping[str, float]) -> dict[str, dict[str, Any]]:
        """One answer per expert and the consensus: score, interval, reliability, statement."""
        return self.assessment.predict(coordinates)

    def outside(self, coordinates: Mapping[str, float]) -> list[dict[str, Any]]:
        """The features of a trial that lie outside every reference trial's."""
        ranges = self.assessment.ranges
        return outside_reference(coordinates, {n: ranges[n] for n in FEATURE_NAMES})

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": self.version,
            "transform": self.transform.to_dict(),
            "fit_settings": dict(self.fit_settings),
            "labels": list(self.labels),
            "roles": list(self.roles),
            "parameters": [list(p) for p in self.parameters],
            "features": [list(f) for f in self.features],
            "scores": {e: list(s) for e, s in self.scores.items()},
            "predictors": {e: [p.to_dict() for p in ps] for e, ps in self.predictors.items()},
            "assessment": self.assessment.to_dict(),
        } | ({} if self.subjects is None else {"subjects": list(self.subjects)})

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ReferenceModel:
        """Load a stored reference; one stored before assessments existed is re-learnt from
        its parameters and scores (deterministic, a few seconds). One stored before subjects
        were kept has ``subjects`` None."""
        subjects = data.get("subjects")
        if "assessment" not in data:
            return reference_from_parameters(
                data["labels"],
                data["roles"],
                np.array(data["parameters"], dtype=float),
                data["scores"],
                data["fit_settings"],
                subjects=subjects,
            )
        return cls(
            version=str(data["version"]),
            transform=ReferenceTransform.from_dict(data["transform"]),
            fit_settings=dict(data["fit_settings"]),
            labels=tuple(data["labels"]),
            roles=tuple(data["roles"]),
            parameters=tuple(tuple(float(v) for v in p) for p in data["parameters"]),
            features=tuple(tuple(float(v) for v in f) for f in data["features"]),
            scores={e: tuple(s) for e, s in data["scores"].items()},
            predictors={
                e: tuple(ScorePredictor.from_dict(p) for p in ps)
                for e, ps in data["predictors"].items()
            },
            assessment=ReferenceAssessment.from_dict(data["assessment"]),
            subjects=_subjects(subjects, len(data["labels"])),
        )


def _fit_settings(overrides: Mapping[str, Any]) -> dict[str, Any]:
    unknown = set(overrides) - set(DEFAULT_FIT_SETTINGS)
    if unknown:
        raise ReferenceSetError(f"unknown fit settings {sorted(unknown)}")
    return DEFAULT_FIT_SETTINGS | dict(overrides)


def _fit_cohort(
    trials: Iterable[Any], settings: Mapping[str, Any], progress: Any = None
) -> list[tuple[CohortTrial, ForceModelFit]]:
    cohort = sorted((_as_cohort_trial(t) for t in trials), key=lambda t: t.label)
    labels = [t.label for t in cohort]
    if len(set(labels)) != len(labels):
        raise ReferenceSetError("reference trial labels must be unique")
    fitted = []
    for number, trial in enumerate(cohort, start=1):
        fitted.append((trial, fit_force_model(trial.profiles, **settings)))
        if progress is not None:
            progress(f"fitted trial {trial.label} ({number}/{len(cohort)})")
    return fitted


def _score(value: float | None) -> float | None:
    """A 0-3 score as the reference keeps it: a whole point as an int (so the version hash of
    a cohort of whole points is the one it always was), any other value as given (2.4)."""
    if value is None:
        return None
    number = float(value)
    return int(number) if number.is_integer() else number


def _subjects(subjects: Sequence[Any] | None, n: int) -> tuple[str, ...] | None:
    """Each trial's subject as text, or None; refused unless there is one per trial."""
    if subjects is None:
        return None
    named = tuple(str(s) for s in subjects)
    if len(named) != n or not all(named):
        raise ReferenceSetError(f"subjects must name one subject for each of the {n} trials")
    return named


def reference_from_parameters(
    labels: Sequence[str],
    roles: Sequence[str],
    parameters: np.ndarray,
    scores: Mapping[str, Sequence[float | None]],
    settings: Mapping[str, Any],
    *,
    level: float = DEFAULT_LEVEL,
    progress: Any = None,
    subjects: Sequence[str] | None = None,
) -> ReferenceModel:
    """Everything a reference learns from its trials' fitted parameters (no HMM fit here).

    Feature axes, per-expert candidate predictors with their strict leave-one-out record and
    the nested assessment (:func:`~forceskill.analysis.assessment.assess_reference`).
    ``progress(done, total)`` is called after each outer fold. ``subjects`` (one per trial, or
    None) is kept for the evidence's folds and changes nothing learnt.
    """
    parameters = np.asarray(parameters, dtype=float)
    transform = fit_reference_transform(parameters)
    coordinates = [_coordinates(transform, p) for p in parameters]
    labels = tuple(labels)
    scores = {e: tuple(_score(v) for v in s) for e, s in sorted(scores.items())}
    assessment = assess_reference(labels, parameters, score_targets(scores), level, progress)
    predictors = {}
    for expert in scores:
        headline = assessment.headlines.get(expert)
        if headline is None:
            continue
        rated = np.flatnonzero(headline.rated)
        nearest = candidate_name(CANDIDATES[0])
        predictors[expert] = tuple(
            train_predictor(
                expert,
                method,
                space,
                [labels[i] for i in rated],
                [coordinates[i] for i in rated],
                [scores[expert][i] for i in rated],
                None if k == 0 else headline.inner_mae[nearest],
                loo_predictions=headline.inner_loo[candidate_name((method, space))],
            )
            for k, (method, space) in enumerate(CANDIDATES)
        )
    content = {
        "transform": transform.version,
        "settings": dict(settings),
        "labels": labels,
        "parameters": parameters.tolist(),
        "scores": scores,
    }
    digest = hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()[:12]
    return ReferenceModel(
        version=f"reference-{digest}",
        transform=transform,
        fit_settings=dict(settings),
        labels=labels,
        roles=tuple(roles),
        parameters=tuple(tuple(float(v) for v in p) for p in parameters),
        features=tuple(tuple(float(c[name]) for name in FEATURE_NAMES) for c in coordinates),
        scores=scores,
        predictors=predictors,
        assessment=assessment,
        subjects=_subjects(subjects, len(labels)),
    )


def _reference_from_fits(
    fitted: Sequence[tuple[CohortTrial, ForceModelFit]],
    settings: Mapping[str, Any],
    progress: Any = None,
) -> ReferenceModel:
    experts = sorted({e for t, _ in fitted for e in t.scores})
    subjects = [t.subject for t, _ in fitted if t.subject is not None]
    if subjects and len(subjects) != len(fitted):
        raise ReferenceSetError("either every reference trial names its subject or none does")
    return reference_from_parameters(
        [t.label for t, _ in fitted],
        [t.role for t, _ in fitted],
        np.array([fit.parameter_vector() for _, fit in fitted]),
        {e: [t.scores.get(e) for t, _ in fitted] for e in experts},
        settings,
        progress=progress,
        subjects=subjects or None,
    )


def build_reference(
    trials: Iterable[Any], *, progress: Any = None, **fit_settings: Any
) -> ReferenceModel:
    """Fit the reference trials and freeze the feature axes and score predictors.

    Parameters
    ----------
    trials : iterable of reference trials (see the module docstring)
    progress : callable(str), optional
        Told after each trial's fit and each outer leave-one-out fold.
    **fit_settings
        Overrides of :data:`DEFAULT_FIT_SETTINGS` (the published analysis by default).

    Returns
    -------
    ReferenceModel
    """
    settings = _fit_settings(fit_settings)
    folds = None if progress is None else lambda i, n: progress(f"leave-one-out fold {i}/{n}")
    return _reference_from_fits(_fit_cohort(trials, settings, progress), settings, folds)


@dataclass(frozen=True)
class TrialAnalysis:
    """Everything computed for one trial against a reference.

    ``answers``: one per expert and the consensus (``ReferenceAssessment.predict``);
    ``predictions``: every candidate predictor's value. ``to_dict()["predictions"]`` is the
    answers, each with its expert's candidates under ``"details"`` (the details table).
    """

    reference_version: str
    fit: ForceModelFit
    coordinates: dict[str, float]
    positions: tuple[FeaturePosition, ...]
    answers: dict[str, dict[str, Any]]
    predictions: tuple[ScorePrediction, ...]
    metrics: ForceMetrics
    check: PredictiveCheck
    messages: tuple[str, ...]
    outside: tuple[dict[str, Any], ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {
            "reference_version": self.reference_version,
            "fit": self.fit.to_dict(),
            "parameters": {name: self.coordinates[name] for name in PARAMETER_NAMES},
            "principal_components": {
                key: value for key, value in self.coordinates.items() if key.startswith("pc")
            },
            "features": {name: self.coordinates[name] for name in FEATURE_NAMES},
            "positions": [asdict(p) for p in self.positions],
            "predictions": {
                t: dict(a) | {"details": [p.to_dict() for p in self.predictions if p.expert == t]}
                for t, a in self.answers.items()
            },
            "outside_reference": [dict(m) for m in self.outside],
            "metrics": self.metrics.to_dict(),
            "predictive_check": self.check.to_dict(),
            "messages": list(self.messages),
        }


def analyse_trial(
    profiles: Any,
    reference: ReferenceModel,
    *,
    dt: float | None = None,
    force_scale: float = 1.0,
    n_synthetic: int = 200,
    random_state: int = 0,
) -> TrialAnalysis:
    """Fit one trial with the reference's settings and place it on the reference.

    Parameters
    ----------
    profiles : array-like, shape (n_incisions, n_samples)
        Onset-aligned incision forces, in the units of ``force_scale``.
    reference : ReferenceModel
    dt : float, optional
        The trial's sampling step; defaults to the reference's. A different step is analysed
        but flagged: transition probabilities are per sample, so features are not comparable.
    force_scale : float
        The fixed force that normalises this trial to the reference's units (1.0 when the
        profiles are already normalised); metrics stay in the input units.
    n_synthetic : int
        Synthetic profiles for the predictive check.
    random_state : int
        Seed of the predictive check's draws.

    Returns
    -------
    TrialAnalysis
    """
    if not (np.isfinite(force_scale) and force_scale > 0):
        raise ReferenceSetError(f"force_scale must be positive and finite, got {force_scale!r}")
    settings = dict(reference.fit_settings)
    messages = []
    if dt is not None and not np.isclose(dt, settings["dt"], rtol=1e-3):
        messages.append(
            f"trial sampled every {dt:.4g} s but the reference every {settings['dt']:.4g} s; "
            "resample to the reference rate for comparable features"
        )
        settings["dt"] = dt
    cropped = prepare_profiles(profiles, settings["window"])
    fit = fit_force_model(cropped / force_scale, **settings)
    messages += list(fit.messages)
    coordinates = reference.coordinates(fit.parameter_vector())
    features = [coordinates[name] for name in FEATURE_NAMES]
    outside = reference.outside(coordinates)
    if outside:
        named = ", ".join(f"{m['name']} ({m['side']} every reference trial)" for m in outside)
        messages.append(f"the trial lies outside the reference on {named}")
    return TrialAnalysis(
        reference_version=reference.version,
        fit=fit,
        coordinates=coordinates,
        positions=tuple(reference.positions(features)),
        answers=reference.answers(coordinates),
        predictions=tuple(reference.predict(coordinates)),
        outside=tuple(outside),
        metrics=force_metrics(cropped, settings["dt"]),
        check=predictive_check(fit, cropped / force_scale, n_synthetic, random_state),
        messages=tuple(messages),
    )


def reference_report(trials: Iterable[Any], **fit_settings: Any) -> list[dict[str, Any]]:
    """Per reference trial: fit, log-likelihood, stability, features and predictions.

    ``predictions`` are each trial's answers from the reference learnt without it (the nested
    leave-one-out); ``predictor_details`` every candidate's strict leave-one-out value for the
    rated trials and its plain prediction for the unrated ones. No trial predicts itself.

    Returns
    -------
    list of dict, sorted by label, JSON-safe.
    """
    settings = _fit_settings(fit_settings)
    fitted = _fit_cohort(trials, settings)
    reference = _reference_from_fits(fitted, settings)
    report = []
    for trial, fit in fitted:
        coordinates = reference.coordinates(fit.parameter_vector())
        details = []
        for ps in reference.predictors.values():
            for p in ps:
                prediction = p.predict(coordinates)
                if trial.label in p.labels:
                    left_out = p.loo_predictions[p.labels.index(trial.label)]
                    prediction = replace(prediction, value=left_out)
                details.append(prediction.to_dict())
        report.append(
            {
                "label": trial.label,
                "role": trial.role,
                "scores": dict(trial.scores),
                "reference_version": reference.version,
                "parameters": {name: coordinates[name] for name in PARAMETER_NAMES},
                "loglik": fit.loglik,
                "loglik_per_sample": fit.loglik_per_sample,
                "stability": fit.stability,
                "n_best": fit.n_best,
                "n_starts": fit.n_starts,
                "converged": fit.converged,
                "degenerate": fit.degenerate,
                "features": {name: coordinates[name] for name in FEATURE_NAMES},
                "principal_components": {f"pc{j}": coordinates[f"pc{j}"] for j in (1, 2, 3)},
                "predictions": {
                    t: vars(i).copy() for t, i in reference.assessment.loo[trial.label].items()
                },
                "predictor_details": details,
                "fit": fit.to_dict(),
            }
        )
    return report


def profiles_from_long(
    incisions: Sequence[int], samples: Sequence[int], forces: Sequence[float]
) -> np.ndarray:
    """Profiles from long-format rows ``(incision, sample, force)`` such as a CSV file's.

    Returns
    -------
    ndarray, shape (n_incisions, n_samples)
        Incisions in ascending number, samples in ascending index.

    Raises
    ------
    InvalidProfilesError
        Repeated (incision, sample) pairs, or an incision whose sample indices are not
        0, 1, ..., n-1 (gaps), or incisions of unequal length.
    """
    if not (len(incisions) == len(samples) == len(forces)) or not incisions:
        raise InvalidProfilesError("incision, sample and force columns must be equally long")
    rows: dict[int, dict[int, float]] = {}
    for incision, sample, force in zip(incisions, samples, forces, strict=True):
        by_sample = rows.setdefault(int(incision), {})
        if int(sample) in by_sample:
            raise InvalidProfilesError(f"incision {incision}: sample {sample} appears twice")
        by_sample[int(sample)] = float(force)
    profiles = []
    for incision in sorted(rows):
        indices = sorted(rows[incision])
        if indices != list(range(len(indices))):
            raise InvalidProfilesError(
                f"incision {incision}: sample indices must run 0..n-1 without gaps"
            )
        profiles.append([rows[incision][i] for i in indices])
    return prepare_profiles(profiles, window=None)


def expert_agreement(reference: ReferenceModel) -> list[IntraclassCorrelation]:
    """ICC (all six forms) of the experts on the trials every expert rated."""
    experts = sorted(reference.scores)
    table = [
        [reference.scores[e][i] for e in experts]
        for i in range(len(reference.labels))
        if all(reference.scores[e][i] is not None for e in experts)
    ]
    return intraclass_correlations(np.array(table, dtype=float))
