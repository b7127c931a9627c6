"""Schemas of fits, features, predictions and cohort analytics (numbers nested as mappings)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field

from forceskill.api.schemas.common import Integer, StrictInput


class AnalysedOn(BaseModel):
    version: str
    name: str


class FitStateRead(BaseModel):
    """Whether a trial is analysed on the active reference, and if not, on which version."""

    trial_id: int
    state: Literal["fitted", "analysed_on_other", "not_fitted"]
    reference_version: str | None
    reference_name: str | None
    analysed_on: AnalysedOn | None


class TrialFitRead(BaseModel):
    """A trial's force-model fit with what it is projected on, and everything derived."""

    trial_id: int
    model_fit_id: int
    reference_version: str
    code_version: str
    log_likelihood: float
    n_starts: int
    n_best: int
    converged: bool
    degenerate: str | None
    settings: dict[str, Any]
    fit: dict[str, Any]
    parameters: dict[str, float]
    principal_components: dict[str, float]
    features: dict[str, float]
    positions: list[dict[str, Any]]
    predictions: dict[str, dict[str, Any]]  # per expert and "consensus": one answer
    metrics: dict[str, float]
    predictive_check: dict[str, Any]
    messages: list[str]


class FeaturesRead(BaseModel):
    trial_id: int
    reference_version: str
    features: dict[str, float]
    principal_components: dict[str, float]
    positions: list[dict[str, Any]]


EvidenceState = Literal["ready", "computing", "failed", "not_requested"]


class EvidenceStateRead(BaseModel):
    """A reference version's stored evidence (``ready``), or why there is none yet."""

    state: EvidenceState
    message: str | None
    job_id: int | None
    evidence: dict[str, Any] | None


class TargetAnswerRead(BaseModel):
    """One target's answer as the evidence allows it: the predicted score and its interval
    only where the target is reliable (Holm-corrected p below 0.05), else null and a sentence."""

    target: str
    reliable: bool
    headline: bool = Field(description="reliable and inside the reference: shown prominently")
    held_out: bool = Field(
        description="a reference trial, answered by the reference learnt without its subject"
    )
    score: float | None
    low: float | None
    high: float | None
    constant: float
    constant_low: float
    constant_high: float
    level: float
    interval_method: str
    mean_width: float
    constant_mean_width: float
    permutation_p: float
    permutation_p_holm: float
    held_out_mae: float
    baseline_mae: float
    statement: str | None
    outside: list[dict[str, Any]]


class PredictionEvidenceRead(BaseModel):
    """A trial's answers on its reference's stored evidence; none while it is computed."""

    state: EvidenceState
    message: str | None
    job_id: int | None
    unit: str | None = None
    prespecified: dict[str, Any] | None = None
    permutations: int | None = None
    seed: int | None = None
    alpha: float | None = None
    level: float | None = None
    family: str | None = None
    targets: dict[str, TargetAnswerRead]
    skipped: dict[str, str]


class PredictionsRead(BaseModel):
    trial_id: int
    reference_version: str
    predictions: dict[str, dict[str, Any]]  # per expert and "consensus": the first-round answer
    evidence: PredictionEvidenceRead


class SyntheticRead(BaseModel):
    dt: float
    unit: str
    random_state: int
    velocity: list[list[float]]
    displacement: list[list[float]]
    force: list[list[float]]


class SkippedTrial(BaseModel):
    """A visible trial left out of the cohort analytics because it cannot be analysed."""

    trial_id: int
    label: str
    reason: str


class CohortAnalyticsRead(BaseModel):
    reference_version: str
    points: list[dict[str, Any]]
    agreement: dict[str, Any]
    correlations: dict[str, list[dict[str, Any]]]
    force_by_score: dict[str, Any]
    predictors: list[dict[str, Any]]
    skipped: list[SkippedTrial]


class SubjectFitCreate(StrictInput):
    trial_ids: list[Integer] = Field(min_length=1, max_length=100)


class SubjectFitRead(BaseModel):
    subject: str
    trials: list[str]
    reference_version: str
    fit: dict[str, Any]
    parameters: dict[str, float]
    features: dict[str, float]
    predictions: dict[str, dict[str, Any]]  # per expert and "consensus": one answer
    metrics: dict[str, float]
    messages: list[str]


class ReferenceRead(BaseModel):
    """The active reference: which stored version it is (id, name, shipped or the site's own),
    its trials, settings and score predictors."""

    id: int
    name: str
    is_shipped: bool = Field(description="the shipped cohort's reference, not a site-built one")
    version: str
    code_version: str
    labels: list[str]
    roles: list[str]
    fit_settings: dict[str, Any]
    predictors: list[dict[str, Any]]
    evidence: EvidenceStateRead


class IncisionFeedbackRead(BaseModel):
    """Peak and mean force (N, null when uncalibrated) and steadiness percentile (0-100)."""

    index: int
    side: str
    excision_number: int
    duration_s: float
    peak_n: float | None
    mean_n: float | None
    peak_normalised: float
    mean_abs_derivative_normalised_per_s: float
    steadiness_percentile: float
