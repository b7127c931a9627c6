"""Schemas of the report endpoints: plotly figure JSON plus the numbers the pages print."""

from __future__ import annotations

from datetime import date, datetime
from typing import Any

from pydantic import BaseModel

from forceskill.api.schemas.analysis import PredictionEvidenceRead

Figure = dict[str, Any]


class MetricRead(BaseModel):
    name: str
    label: str
    value: float
    unit: str


class SurgeonRangeRead(BaseModel):
    """The surgeons' range every page states (``analysis.surgeon_range``): lowest to highest of
    ``n`` surgeon trials, its definition and, on few trials, what that supports."""

    low: float
    high: float
    n: int
    definition: str
    caveat: str | None
    statement: str  # the definition and the caveat, as the pages show them
    indicative: bool


class PredictionHeadlineRead(BaseModel):
    """The one predicted score shown first (the consensus with its interval), or why none is."""

    shown: bool
    sentence: str
    reason: str | None
    basis: str | None = None
    score: float | None = None
    low: float | None = None
    high: float | None = None
    level: float | None = None


class TrialFiguresRead(BaseModel):
    """A trial report: its figures, the plain-language reading of the fit and the tables."""

    trial_id: int
    label: str
    subject_id: int
    subject_code: str
    calibrated: bool
    unit: str
    reference_version: str
    reference_name: str  # the version's name (its hash for fits stored before names existed)
    reading: list[str]
    metrics: list[MetricRead]
    positions: list[dict[str, Any]]
    surgeon_ranges: dict[str, SurgeonRangeRead]  # per feature: what positions compare with
    proficiency_standard: dict[str, Any]  # the site's standard per feature, this trial judged
    predictions: PredictionEvidenceRead  # per expert and "consensus", as the evidence allows
    prediction_headline: PredictionHeadlineRead
    expert_answers_note: str  # why the experts' own answers are folded and may disagree
    messages: list[str]
    figures: dict[str, Figure]


class SubjectTrialSummary(BaseModel):
    trial_id: int
    label: str
    attempt: int
    performed_on: date | None
    created_at: datetime
    calibrated: bool
    features: dict[str, float]


class SubjectFiguresRead(BaseModel):
    """A subject report: the analysed trials in order, benchmarks and figures."""

    subject_id: int
    code: str
    role: str
    reference_version: str
    reference_name: str
    trials: list[SubjectTrialSummary]
    skipped: list[str]
    feature_benchmarks: dict[str, SurgeonRangeRead]
    score_predictors: dict[str, dict[str, Any]]  # only the targets the evidence calls reliable
    score_benchmarks: dict[str, SurgeonRangeRead]
    score_evidence: dict[str, Any]  # the evidence's state and a sentence per target not drawn
    proficiency: dict[str, dict[str, Any]] = {}
    figures: dict[str, Figure]


class CohortTrialSummary(BaseModel):
    trial_id: int
    label: str
    subject: str
    role: str
    performed_on: date | None
    scores: dict[str, float | None]


class CohortFiguresRead(BaseModel):
    """The cohort view: figures, agreement, correlations and group tests of the chosen trials."""

    reference_version: str
    n_trials: int
    trials: list[CohortTrialSummary]
    experts: list[str]
    agreement: dict[str, Any]
    correlations: dict[str, list[dict[str, Any]]]
    group_tests: dict[str, dict[str, Any]]
    evidence: dict[str, Any]  # the active reference's evidence per target and the yardstick
    proficiency_standard: dict[str, Any]  # the site's standard per feature, trials meeting it
    skipped: list[str]
    figures: dict[str, Figure]
