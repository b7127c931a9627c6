"""The tables of progression criteria: each version an instructor sets, each trial's outcome, and
the trainee's goal and self-assessment of a trial.

A criterion is never edited: setting one adds a version (``progression_criterion``), with the
proficiency standard it uses copied in. A trial's outcome (``trial_outcome``) is computed when
its analysis is stored and names the version in force then, so a changed criterion never
rewrites a past outcome. Reaching proficiency and relapsing are stored as events
(``progression_event``), once per subject, kind and criterion version.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    CheckConstraint,
    Float,
    ForeignKey,
    Integer,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import Mapped, mapped_column

from forceskill.storage.base import Base, utcnow


class ProgressionCriterion(Base):
    """One version of a cohort's criterion and the sequential tests' settings.

    ``rule``: what makes a trial a success (a score threshold, features against the site's
    standard copied in, how they combine); ``streak``: successes in a row for proficiency;
    ``acceptable``/``unacceptable``: the failure rates p0 < p1; ``limits``: the CUSUM and
    LC-CUSUM limits, given or chosen (with how); ``gaussian``: the optional Gaussian CUSUM of
    the predicted score; ``stuck_window``: the trials without a new best that make a trainee stuck.
    """

    __tablename__ = "progression_criterion"
    __table_args__ = (
        UniqueConstraint("cohort_id", "version"),
        CheckConstraint("streak BETWEEN 1 AND 20", name="streak_range"),
        CheckConstraint("acceptable > 0 AND acceptable < unacceptable", name="rates_order"),
        CheckConstraint("unacceptable < 1", name="unacceptable_range"),
        CheckConstraint("stuck_window BETWEEN 2 AND 50", name="stuck_window_range"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    cohort_id: Mapped[int] = mapped_column(ForeignKey("cohort.id", ondelete="CASCADE"))
    version: Mapped[int] = mapped_column(Integer)
    rule: Mapped[dict[str, Any]] = mapped_column(JSON)
    streak: Mapped[int] = mapped_column(Integer)
    acceptable: Mapped[float] = mapped_column(Float)
    unacceptable: Mapped[float] = mapped_column(Float)
    limits: Mapped[dict[str, Any]] = mapped_column(JSON)
    gaussian: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    stuck_window: Mapped[int] = mapped_column(Integer)
    created_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("user_account.id", ondelete="SET NULL")
    )
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class TrialOutcome(Base):
    """A trial's success or failure under the criterion version in force when its fit was stored.

    ``score``/``score_low``: the predicted consensus score and its interval's lower bound (0-3);
    ``detail``: each part of the rule with its value and whether it was met.
    """

    __tablename__ = "trial_outcome"

    id: Mapped[int] = mapped_column(primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trial.id", ondelete="CASCADE"), index=True)
    model_fit_id: Mapped[int] = mapped_column(
        ForeignKey("model_fit.id", ondelete="CASCADE"), unique=True
    )
    criterion_id: Mapped[int] = mapped_column(
        ForeignKey("progression_criterion.id", ondelete="RESTRICT"), index=True
    )
    success: Mapped[bool] = mapped_column(Boolean)
    score: Mapped[float | None] = mapped_column(Float)
    score_low: Mapped[float | None] = mapped_column(Float)
    detail: Mapped[dict[str, Any]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class ProgressionEvent(Base):
    """A trainee reached proficiency or relapsed under one criterion version, stored once.

    ``trial_id``/``number``: the practice trial at which the sequence reached it and its 1-based
    position among the judged practice trials; ``cause``: what recorded it, the storing of an
    outcome (``outcome``) or the setting of the version (``criterion``, for trainees whose stored
    outcomes already meet it). Unique per subject, criterion version and kind: judging again or
    recomputing never adds a second, and a later version adds its own beside it.
    """

    __tablename__ = "progression_event"
    __table_args__ = (
        UniqueConstraint("subject_id", "criterion_id", "kind"),
        CheckConstraint("kind IN ('proficient', 'relapse')", name="kind_values"),
        CheckConstraint("cause IN ('outcome', 'criterion')", name="cause_values"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    subject_id: Mapped[int] = mapped_column(
        ForeignKey("subject.id", ondelete="CASCADE"), index=True
    )
    trial_id: Mapped[int] = mapped_column(ForeignKey("trial.id", ondelete="CASCADE"), index=True)
    criterion_id: Mapped[int] = mapped_column(
        ForeignKey("progression_criterion.id", ondelete="RESTRICT"), index=True
    )
    kind: Mapped[str] = mapped_column(String(16))
    number: Mapped[int] = mapped_column(Integer)
    cause: Mapped[str] = mapped_column(String(16))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class TrialGoal(Base):
    """A trainee's goal for a trial, set before it records, and their rating of it afterwards.

    ``metric``/``comparison``/``value``: an optional measurable goal (say peak force below 3 N),
    judged on the trial's stored metrics; ``self_score``: the trainee's 0-3 score of the trial.
    """

    __tablename__ = "trial_goal"
    __table_args__ = (
        CheckConstraint(
            "self_score IS NULL OR self_score BETWEEN 0 AND 3", name="self_score_range"
        ),
    )

    trial_id: Mapped[int] = mapped_column(
        ForeignKey("trial.id", ondelete="CASCADE"), primary_key=True
    )
    text: Mapped[str] = mapped_column(String(200), default="")
    metric: Mapped[str | None] = mapped_column(String(32))
    comparison: Mapped[str | None] = mapped_column(String(8))
    value: Mapped[float | None] = mapped_column(Float)
    goal_set_at: Mapped[datetime | None]
    self_score: Mapped[int | None] = mapped_column(Integer)
    self_comment: Mapped[str] = mapped_column(Text, default="")
    self_rated_at: Mapped[datetime | None]
