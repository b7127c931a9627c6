"""The tables of progression: feedback schedules per cohort and subject, and the one of each trial.

A trial keeps the schedule that was in force when its recording started (``trial_feedback``),
so changing a cohort's or subject's schedule never rewrites what a past trial was shown.
"""

from __future__ import annotations

import enum
from datetime import datetime

from sqlalchemy import Boolean, CheckConstraint, Float, ForeignKey, Integer
from sqlalchemy.orm import Mapped, mapped_column

from forceskill.storage.base import Base, str_enum, utcnow


class FeedbackKind(enum.StrEnum):
    """How the live page gives force feedback during a trial (docs/progression.md)."""

    CONTINUOUS = "continuous"
    BANDWIDTH = "bandwidth"
    FADED = "faded"
    SUMMARY = "summary"
    NONE = "none"


class ScheduleSource(enum.StrEnum):
    """Where a trial's schedule came from."""

    DEFAULT = "default"
    COHORT = "cohort"
    SUBJECT = "subject"
    RETENTION = "retention"


class CohortFeedbackSchedule(Base):
    """A cohort's default schedule and the days a retention test must wait after practice."""

    __tablename__ = "cohort_feedback_schedule"
    __table_args__ = (
        CheckConstraint("retention_days BETWEEN 1 AND 365", name="retention_days_range"),
    )

    cohort_id: Mapped[int] = mapped_column(
        ForeignKey("cohort.id", ondelete="CASCADE"), primary_key=True
    )
    kind: Mapped[FeedbackKind] = mapped_column(str_enum(FeedbackKind))
    retention_days: Mapped[int] = mapped_column(Integer)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)


class SubjectFeedbackSchedule(Base):
    """A subject's schedule, overriding their cohort's."""

    __tablename__ = "subject_feedback_schedule"

    subject_id: Mapped[int] = mapped_column(
        ForeignKey("subject.id", ondelete="CASCADE"), primary_key=True
    )
    kind: Mapped[FeedbackKind] = mapped_column(str_enum(FeedbackKind))
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)


class TrialFeedback(Base):
    """The schedule a trial was recorded under, fixed when it was created (its recording start).

    ``faded_share`` is the share of incisions given feedback under ``faded`` (else None);
    ``band_low_n``/``band_high_n`` the band in newtons under ``bandwidth`` (else None).
    """

    __tablename__ = "trial_feedback"
    __table_args__ = (
        CheckConstraint("faded_share IS NULL OR faded_share BETWEEN 0 AND 1", name="share_range"),
    )

    trial_id: Mapped[int] = mapped_column(
        ForeignKey("trial.id", ondelete="CASCADE"), primary_key=True
    )
    kind: Mapped[FeedbackKind] = mapped_column(str_enum(FeedbackKind))
    source: Mapped[ScheduleSource] = mapped_column(str_enum(ScheduleSource))
    faded_share: Mapped[float | None] = mapped_column(Float)
    band_low_n: Mapped[float | None] = mapped_column(Float)
    band_high_n: Mapped[float | None] = mapped_column(Float)
    retention_test: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
