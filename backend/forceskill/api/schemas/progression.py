"""Feedback schedules: a cohort's default, a subject's override, and a trial's stored one."""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, Field

from forceskill.api.schemas.common import Integer, StrictInput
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
