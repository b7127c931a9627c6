"""Feedback schedules: a cohort's default, a subject's override, and a trial's stored one."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, Field

from forceskill.analysis.experts import SCORE_RANGE
from forceskill.analysis.features import FEATURE_NAMES
from forceskill.api.schemas.common import Boolean, Integer, Number, PlainText, StrictInput
from forceskill.services.progression.criteria import (
    MAX_HORIZON,
    CampaignPart,
    CriterionInput,
    FeaturePart,
    GaussianPart,
    ScorePart,
)
from forceskill.services.progression.goals import GOAL_METRICS, MAX_COMMENT, MAX_TEXT
from forceskill.services.progression.schedules import DEFAULT_RETENTION_DAYS, RETENTION_DAYS_RANGE
from forceskill.storage.models_progression import FeedbackKind, ScheduleSource


class CohortScheduleSet(StrictInput):
    """A cohort's default schedule and the days a retention test waits after practice."""

    kind: FeedbackKind
    retention_days: Integer = Field(
        default=DEFAULT_RETENTION_DAYS,
        ge=RETENTION_DAYS_RANGE[0],
        le=RETENTION_DAYS_RANGE[1],
        description="days",
    )


class CohortScheduleRead(BaseModel):
    cohort_id: int
    kind: FeedbackKind
    retention_days: int = Field(description="days")
    set: bool = Field(description="false: never set, the defaults apply")
    updated_at: datetime | None


class SubjectScheduleSet(StrictInput):
    """A subject's override of the cohort's schedule; null removes it."""

    kind: FeedbackKind | None


class SubjectScheduleRead(BaseModel):
    subject_id: int
    override: FeedbackKind | None
    kind: FeedbackKind = Field(description="the schedule the subject's next trial records under")
    source: ScheduleSource
    retention_days: int = Field(description="days")
    next_faded_share: float = Field(description="share of incisions shown if the kind is faded")


class BandRead(BaseModel):
    low: float = Field(description="N")
    high: float = Field(description="N")


class TrialScheduleRead(BaseModel):
    trial_id: int
    kind: FeedbackKind
    source: ScheduleSource | None = Field(description="null: recorded before schedules existed")
    recorded: bool
    faded_share: float | None
    band_n: BandRead | None = Field(description="the band under bandwidth, N")
    retention_test: bool
    shown_incisions: list[int] = Field(description="1-based incisions given live feedback")


# --- criteria, outcomes and progression (issue 24 items 1-3, 5) ---

Rate = Annotated[Number, Field(gt=0, lt=1)]


class ScorePartSet(StrictInput):
    """Success needs the predicted consensus score (0-3) at least ``threshold``."""

    threshold: Number = Field(ge=SCORE_RANGE[0], le=SCORE_RANGE[1], description="0-3 score")
    lower_bound: Boolean = Field(
        default=False, description="judge the prediction interval's lower bound, not the score"
    )


class FeaturePartSet(StrictInput):
    """Success needs each named feature to meet the site's proficiency standard."""

    names: list[Literal[FEATURE_NAMES]] = Field(min_length=1, max_length=len(FEATURE_NAMES))  # type: ignore[valid-type]
    method: Literal["contrasting_groups", "tolerance_interval"] = "tolerance_interval"


class CampaignPartSet(StrictInput):
    """Success needs the trial's consensus rating in a campaign the setter manages at least
    ``threshold`` (the raters' mean final total put on 0-3)."""

    campaign_id: Integer = Field(ge=1, le=2**31 - 1)
    threshold: Number = Field(ge=SCORE_RANGE[0], le=SCORE_RANGE[1], description="0-3 score")


class GaussianSet(StrictInput):
    """The Gaussian CUSUM of the predicted score, signalling a drop below ``target``."""

    target: Number = Field(ge=SCORE_RANGE[0], le=SCORE_RANGE[1], description="0-3 score")
    sd: Number = Field(gt=0, le=3, description="0-3 score")
    shift: Number = Field(ge=0.1, le=5, description="SDs")
    limit: Number | None = Field(default=None, gt=0, le=100)


class CriterionSet(StrictInput):
    """A new version of a cohort's criterion and its sequential tests' settings."""

    score: ScorePartSet | None = None
    features: FeaturePartSet | None = None
    campaign: CampaignPartSet | None = None
    combine: Literal["all", "any"] = "all"
    streak: Integer = Field(default=2, ge=1, le=20, description="successes in a row")
    acceptable: Rate = Field(default=0.1, description="p0, the acceptable failure rate")
    unacceptable: Rate = Field(default=0.3, description="p1, the unacceptable failure rate")
    limit: Number | None = Field(default=None, gt=0, le=100, description="h, given")
    alpha: Number | None = Field(default=None, ge=0.001, le=0.5)
    horizon: Integer | None = Field(default=None, ge=1, le=MAX_HORIZON, description="trials")
    gaussian: GaussianSet | None = None
    stuck_window: Integer = Field(default=5, ge=2, le=50, description="trials")

    def to_input(self) -> CriterionInput:
        return CriterionInput(
            score=None
            if self.score is None
            else ScorePart(self.score.threshold, self.score.lower_bound),
            features=None
            if self.features is None
            else FeaturePart(tuple(self.features.names), self.features.method),
            combine=self.combine,
            streak=self.streak,
            acceptable=self.acceptable,
            unacceptable=self.unacceptable,
            limit=self.limit,
            alpha=self.alpha,
            horizon=self.horizon,
            gaussian=None
            if self.gaussian is None
            else GaussianPart(self.gaussian.target, self.gaussian.sd, self.gaussian.shift),
            gaussian_limit=None if self.gaussian is None else self.gaussian.limit,
            stuck_window=self.stuck_window,
            campaign=None
            if self.campaign is None
            else CampaignPart(self.campaign.campaign_id, self.campaign.threshold),
        )


class CriterionRead(BaseModel):
    id: int = Field(description="the version's id, stored with each outcome it judged")
    cohort_id: int
    version: int
    rule: dict[str, Any] = Field(description="score part, features with their standards copied")
    streak: int
    acceptable: float
    unacceptable: float
    limits: dict[str, Any] = Field(description="cusum, lc_cusum (and gaussian): limit and how")
    gaussian: dict[str, Any] | None
    stuck_window: int
    created_by_id: int | None
    created_at: datetime


class FeatureAvailability(BaseModel):
    usable: bool
    contrasting_groups: bool
    n_expert: int
    n_novice: int
    min_group: int
    reason: str | None = Field(description="why features cannot be used, for the page")


class CampaignChoice(BaseModel):
    id: int
    name: str
    state: Literal["open", "closed"]
    ratings_per_trial: int = Field(description="final ratings an item needs for its consensus")
    n_items: int


class CohortCriterionRead(BaseModel):
    cohort_id: int
    current: CriterionRead | None
    history: list[CriterionRead]
    features: FeatureAvailability
    campaigns: list[CampaignChoice] = Field(
        description="the campaigns the caller manages, whose consensus a criterion may read"
    )


class AssessRead(BaseModel):
    cohort_id: int
    criterion_id: int | None
    judged: int = Field(description="trials given an outcome now")


class OutcomeRead(BaseModel):
    success: bool
    score: float | None = Field(description="predicted consensus score, 0-3")
    score_low: float | None
    criterion_id: int
    criterion_version: int | None
    detail: dict[str, Any]


class ProgressTrial(BaseModel):
    trial_id: int
    label: str
    attempt: int
    created_at: datetime
    schedule: FeedbackKind
    retention_test: bool
    outcome: OutcomeRead | None


class TrialAt(BaseModel):
    number: int = Field(description="1-based position among the judged practice trials")
    trial_id: int
    label: str


class ChartRead(BaseModel):
    score: list[float]
    limit: float
    signal: TrialAt | None
    settings: dict[str, Any] | None = None


class CurveRead(BaseModel):
    fitted: bool
    reason: str | None = None
    family: str | None = None
    plateau: float | None = None
    plateau_interval: list[float] | None = None
    trials_to_plateau: float | None = None
    trials_to_plateau_interval: list[float] | None = None
    curve: list[float] | None = None


class AlertRead(BaseModel):
    kind: Literal["relapse", "deterioration", "stuck"]
    at: TrialAt
    message: str
    event_id: int | None = Field(
        default=None, description="a relapse's stored event under the version in force"
    )
    recorded_at: datetime | None = None


class ProgressionEventRead(BaseModel):
    """Reaching proficiency or relapsing, stored once per subject, kind and criterion version."""

    id: int
    kind: Literal["proficient", "relapse"]
    trial_id: int = Field(description="the practice trial at which it happened")
    number: int = Field(description="1-based position among the judged practice trials")
    criterion_id: int
    criterion_version: int
    cause: Literal["outcome", "criterion"] = Field(
        description="recorded as an outcome was stored, or as a criterion version was set"
    )
    recorded_at: datetime


class SequentialTestsRead(BaseModel):
    proficient: bool
    proficient_at: TrialAt | None
    competence_at: TrialAt | None
    deterioration_at: TrialAt | None
    relapse_at: TrialAt | None
    stuck: bool
    cusum: ChartRead
    lc_cusum: ChartRead
    gaussian: ChartRead | None
    curve: CurveRead
    sequence: list[int]
    alerts: list[AlertRead]


class EndOfPractice(BaseModel):
    trial_ids: list[int]
    mean_score: float | None
    successes: int
    n: int


class RetentionRead(BaseModel):
    trial_id: int
    label: str
    score: float | None
    success: bool | None
    end_of_practice: EndOfPractice
    difference: float | None = Field(description="retention score minus end-of-practice mean")
    days_after: float | None = Field(description="days after the last practice trial")


class ExpertsLevel(BaseModel):
    mean_score: float
    n: int


class GoalSet(StrictInput):
    """A goal for a trial that records: a sentence, and optionally a measurable target."""

    text: PlainText = Field(default="", max_length=MAX_TEXT)
    metric: Literal[tuple(GOAL_METRICS)] | None = None  # type: ignore[valid-type]
    comparison: Literal["below", "above"] | None = None
    value: Number | None = Field(default=None, gt=0, le=1000, description="the metric's unit")


class SelfAssessmentSet(StrictInput):
    """The trainee's score of their own completed trial, on the analyses' 0-3 scale."""

    score: Integer = Field(ge=0, le=3, description="points, 0-3")
    comment: PlainText = Field(default="", max_length=MAX_COMMENT)


class GoalPart(BaseModel):
    text: str
    metric: str | None
    comparison: Literal["below", "above"] | None
    value: float | None
    unit: str | None
    met: bool | None = Field(description="null: no measurable target, or it cannot be judged")
    judged: str = Field(description="what was measured, or why it cannot be judged")
    set_at: datetime


class SelfAssessmentPart(BaseModel):
    score: int | None = Field(description="points, 0-3")
    comment: str
    at: datetime


class TrialGoalRead(BaseModel):
    trial_id: int
    goal: GoalPart | None
    self_assessment: SelfAssessmentPart | None


class SelfAgainstOthers(TrialGoalRead):
    label: str
    model_score: float | None = Field(description="predicted consensus score, 0-3")
    raters_mean: float | None = Field(description="mean of the raters' scores, 0-3")
    raters_n: int


class SubjectProgressRead(BaseModel):
    subject_id: int
    code: str
    cohort_id: int
    judged: int
    trials: list[ProgressTrial]
    retention: list[RetentionRead]
    criterion: CriterionRead | None
    events: list[ProgressionEventRead]
    tests: SequentialTestsRead | None
    experts_level: ExpertsLevel | None
    self_assessment: list[SelfAgainstOthers]
    figures: dict[str, Any] = Field(description="plotly figures")


class ProgressRow(BaseModel):
    subject_id: int
    code: str
    judged: int
    proficient: bool
    trials_to_proficiency: int | None
    stuck: bool
    relapsed: bool
    competence_at: int | None


class CohortAlert(AlertRead):
    subject_id: int
    code: str


class CohortEvent(ProgressionEventRead):
    subject_id: int
    code: str


class CohortProgressRead(BaseModel):
    cohort_id: int
    criterion: CriterionRead | None
    subjects: list[ProgressRow]
    alerts: list[CohortAlert]
    events: list[CohortEvent] = Field(description="the stored progression events, oldest first")
    median_trials_to_proficiency: float | None
    proficient: int
    stuck: int
    relapsed: int
    figures: dict[str, Any] = Field(description="plotly figures")
