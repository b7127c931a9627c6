"""The relational model of forceskill: accounts, cohorts, trials, forces, ratings and fits."""

from __future__ import annotations

import enum
from datetime import date, datetime
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    Date,
    Float,
    ForeignKey,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import Mapped, mapped_column, relationship

from forceskill.storage.base import Base, str_enum, utcnow


class UserRole(enum.StrEnum):
    ADMIN = "admin"
    INSTRUCTOR = "instructor"
    TRAINEE = "trainee"
    RATER = "rater"  # an expert who reaches only their campaigns' queues


class SubjectRole(enum.StrEnum):
    STUDENT = "student"
    SURGEON = "surgeon"
    OTHER = "other"


class TrialStatus(enum.StrEnum):
    RECORDING = "recording"
    COMPLETE = "complete"
    FITTED = "fitted"


class Side(enum.StrEnum):
    UPPER = "upper"
    LOWER = "lower"


class User(Base):
    __tablename__ = "user_account"

    id: Mapped[int] = mapped_column(primary_key=True)
    email: Mapped[str] = mapped_column(String(254), unique=True)
    display_name: Mapped[str] = mapped_column(String(120))
    role: Mapped[UserRole] = mapped_column(str_enum(UserRole))
    password_hash: Mapped[str] = mapped_column(String(255))
    is_active: Mapped[bool] = mapped_column(Boolean, default=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    subject: Mapped[Subject | None] = relationship(back_populates="user", uselist=False)


class ApiToken(Base):
    """A bearer token for REST clients, bridges and robots; only its keyed hash is stored."""

    __tablename__ = "api_token"

    id: Mapped[int] = mapped_column(primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("user_account.id", ondelete="CASCADE"))
    name: Mapped[str] = mapped_column(String(120))
    prefix: Mapped[str] = mapped_column(String(16))
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    scopes: Mapped[list[str]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    last_used_at: Mapped[datetime | None]
    revoked_at: Mapped[datetime | None]

    user: Mapped[User] = relationship()


class LoginSession(Base):
    """A browser session behind the HttpOnly cookie, with its CSRF token."""

    __tablename__ = "login_session"

    id: Mapped[int] = mapped_column(primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("user_account.id", ondelete="CASCADE"))
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    csrf_token: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    expires_at: Mapped[datetime]

    user: Mapped[User] = relationship()


class CohortInstructor(Base):
    __tablename__ = "cohort_instructor"

    cohort_id: Mapped[int] = mapped_column(
        ForeignKey("cohort.id", ondelete="CASCADE"), primary_key=True
    )
    user_id: Mapped[int] = mapped_column(
        ForeignKey("user_account.id", ondelete="CASCADE"), primary_key=True
    )


class Cohort(Base):
    __tablename__ = "cohort"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(120), unique=True)
    description: Mapped[str] = mapped_column(Text, default="")
    is_reference: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    subjects: Mapped[list[Subject]] = relationship(back_populates="cohort")
    instructors: Mapped[list[User]] = relationship(secondary="cohort_instructor")


class Subject(Base):
    """A pseudonymous person who cuts; optionally linked to a trainee account."""

    __tablename__ = "subject"

    id: Mapped[int] = mapped_column(primary_key=True)
    code: Mapped[str] = mapped_column(String(64), unique=True)
    cohort_id: Mapped[int] = mapped_column(ForeignKey("cohort.id", ondelete="RESTRICT"))
    role: Mapped[SubjectRole] = mapped_column(str_enum(SubjectRole))
    user_id: Mapped[int | None] = mapped_column(
        ForeignKey("user_account.id", ondelete="SET NULL"), unique=True
    )
    force_alarm_n: Mapped[float | None] = mapped_column(Float)  # set by instructors
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    cohort: Mapped[Cohort] = relationship(back_populates="subjects")
    user: Mapped[User | None] = relationship(back_populates="subject")
    trials: Mapped[list[Trial]] = relationship(back_populates="subject")


class Instrument(Base):
    """A sensorised scalpel, identified by its serial number."""

    __tablename__ = "instrument"

    id: Mapped[int] = mapped_column(primary_key=True)
    serial: Mapped[str] = mapped_column(String(64), unique=True)
    name: Mapped[str] = mapped_column(String(120))
    description: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    calibrations: Mapped[list[Calibration]] = relationship(
        back_populates="instrument", order_by="Calibration.id"
    )


class Calibration(Base):
    """A load-test fit of one instrument: counts = sensitivity * newtons + offset."""

    __tablename__ = "calibration"

    id: Mapped[int] = mapped_column(primary_key=True)
    instrument_id: Mapped[int] = mapped_column(ForeignKey("instrument.id", ondelete="CASCADE"))
    sensitivity_counts_per_n: Mapped[float] = mapped_column(Float)
    offset_counts: Mapped[float] = mapped_column(Float)
    nonlinearity_pct_fs: Mapped[float | None] = mapped_column(Float)
    hysteresis_pct_fs: Mapped[float | None] = mapped_column(Float)
    accuracy_pct_fs: Mapped[float | None] = mapped_column(Float)
    full_scale_n: Mapped[float | None] = mapped_column(Float)
    load_test: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    instrument: Mapped[Instrument] = relationship(back_populates="calibrations")


class Trial(Base):
    """One sitting of up to 12 incisions by one subject; the unit of fitting.

    Its label is unique within its subject only, so a clash names no other subject's trial."""

    __tablename__ = "trial"
    __table_args__ = (
        UniqueConstraint("subject_id", "attempt"),
        UniqueConstraint("subject_id", "label", name="uq_trial_subject_id_label"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    label: Mapped[str] = mapped_column(String(64))
    subject_id: Mapped[int] = mapped_column(ForeignKey("subject.id", ondelete="CASCADE"))
    attempt: Mapped[int] = mapped_column(Integer)
    performed_on: Mapped[date | None] = mapped_column(Date)
    instrument_id: Mapped[int | None] = mapped_column(
        ForeignKey("instrument.id", ondelete="SET NULL")
    )
    calibration_id: Mapped[int | None] = mapped_column(
        ForeignKey("calibration.id", ondelete="SET NULL")
    )
    status: Mapped[TrialStatus] = mapped_column(str_enum(TrialStatus))
    sample_rate_hz: Mapped[float] = mapped_column(Float)
    reference_force_n: Mapped[float] = mapped_column(Float)
    calibrated: Mapped[bool] = mapped_column(Boolean, default=True)
    notes: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    subject: Mapped[Subject] = relationship(back_populates="trials")
    instrument: Mapped[Instrument | None] = relationship()
    incisions: Mapped[list[Incision]] = relationship(
        back_populates="trial", order_by="Incision.index", cascade="all, delete-orphan"
    )
    ratings: Mapped[list[Rating]] = relationship(back_populates="trial")


class Incision(Base):
    """One cut of a trial, stored as its force profile in newtons and normalised."""

    __tablename__ = "incision"
    __table_args__ = (UniqueConstraint("trial_id", "index"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trial.id", ondelete="CASCADE"))
    index: Mapped[int] = mapped_column(Integer)
    excision_number: Mapped[int] = mapped_column(Integer)
    side: Mapped[Side] = mapped_column(str_enum(Side))
    sample_rate_hz: Mapped[float] = mapped_column(Float)
    force_n: Mapped[list[float] | None] = mapped_column(JSON)
    force_normalised: Mapped[list[float]] = mapped_column(JSON)
    first_seq: Mapped[int | None] = mapped_column(Integer)

    trial: Mapped[Trial] = relationship(back_populates="incisions")


class StreamChunk(Base):
    """Raw samples of one batch as received, keyed by stream and first sequence number
    (exactly once): one binary block of the batch's sample columns
    (:mod:`forceskill.instrument.sample_block`) with its sequence range, not a row a sample."""

    __tablename__ = "stream_chunk"
    __table_args__ = (UniqueConstraint("stream_id", "first_seq"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trial.id", ondelete="CASCADE"), index=True)
    stream_id: Mapped[str] = mapped_column(String(64))
    first_seq: Mapped[int] = mapped_column(Integer)
    last_seq: Mapped[int] = mapped_column(Integer)
    n_samples: Mapped[int] = mapped_column(Integer)
    block: Mapped[bytes] = mapped_column(LargeBinary)
    received_at: Mapped[datetime] = mapped_column(default=utcnow)


class Expert(Base):
    """A rater; ``scale_max`` is the top of the whole-point scale they score on (0..scale_max)."""

    __tablename__ = "expert"

    id: Mapped[int] = mapped_column(primary_key=True)
    code: Mapped[str] = mapped_column(String(32), unique=True)
    name: Mapped[str] = mapped_column(String(120))
    scale_max: Mapped[int] = mapped_column(Integer, default=3, server_default="3")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Rating(Base):
    """One expert's score of one trial on a stated scale, with an optional comment."""

    __tablename__ = "rating"
    __table_args__ = (UniqueConstraint("expert_id", "trial_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    expert_id: Mapped[int] = mapped_column(ForeignKey("expert.id", ondelete="CASCADE"))
    trial_id: Mapped[int] = mapped_column(ForeignKey("trial.id", ondelete="CASCADE"))
    score: Mapped[float | None] = mapped_column(Float)
    scale_min: Mapped[float] = mapped_column(Float, default=0.0)
    scale_max: Mapped[float] = mapped_column(Float, default=3.0)
    raw_score: Mapped[float | None] = mapped_column(Float)
    raw_scale_max: Mapped[float | None] = mapped_column(Float)
    comment: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    expert: Mapped[Expert] = relationship()
    trial: Mapped[Trial] = relationship(back_populates="ratings")


class ReferenceModel(Base):
    """A frozen, versioned reference transform (scaler + PCA + signs) and its predictors.

    Versions are never overwritten; one is active. ``name`` is what reports print,
    ``provenance`` what it was built from (the shipped cohort, or a site's chosen cohorts),
    ``evidence`` what its predictions may claim (kept once its job computed it).
    """

    __tablename__ = "reference_model"

    id: Mapped[int] = mapped_column(primary_key=True)
    version: Mapped[str] = mapped_column(String(64), unique=True)
    is_active: Mapped[bool] = mapped_column(Boolean, default=False)
    settings: Mapped[dict[str, Any]] = mapped_column(JSON)
    data: Mapped[dict[str, Any]] = mapped_column(JSON)
    code_version: Mapped[str] = mapped_column(String(32))
    name: Mapped[str] = mapped_column(String(120), default="")
    provenance: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    built_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("user_account.id", ondelete="SET NULL")
    )
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    evidence: Mapped[dict[str, Any] | None] = mapped_column(JSON, default=None)
    """What force may claim on this version (``services/assessment/reference_evidence``):
    NULL until its evidence job has stored it."""


class ModelFit(Base):
    """A force-model fit of one trial with the settings and code that produced it."""

    __tablename__ = "model_fit"

    id: Mapped[int] = mapped_column(primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trial.id", ondelete="CASCADE"), index=True)
    settings: Mapped[dict[str, Any]] = mapped_column(JSON)
    parameters: Mapped[dict[str, Any]] = mapped_column(JSON)
    log_likelihood: Mapped[float] = mapped_column(Float)
    n_starts: Mapped[int] = mapped_column(Integer)
    n_best: Mapped[int] = mapped_column(Integer)
    converged: Mapped[bool] = mapped_column(Boolean)
    degenerate: Mapped[str | None] = mapped_column(Text)
    code_version: Mapped[str] = mapped_column(String(32))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class TrialFeatures(Base):
    """Features and predicted expert scores of one fit, projected on one reference model."""

    __tablename__ = "trial_features"
    __table_args__ = (UniqueConstraint("model_fit_id", "reference_model_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    model_fit_id: Mapped[int] = mapped_column(ForeignKey("model_fit.id", ondelete="CASCADE"))
    reference_model_id: Mapped[int] = mapped_column(
        ForeignKey("reference_model.id", ondelete="CASCADE")
    )
    features: Mapped[dict[str, Any]] = mapped_column(JSON)
    predictions: Mapped[dict[str, Any]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class AuditEntry(Base):
    """Who changed what, when: one row per state-changing action."""

    __tablename__ = "audit_log"

    id: Mapped[int] = mapped_column(primary_key=True)
    at: Mapped[datetime] = mapped_column(default=utcnow, index=True)
    user_id: Mapped[int | None] = mapped_column(ForeignKey("user_account.id", ondelete="SET NULL"))
    action: Mapped[str] = mapped_column(String(32))
    entity: Mapped[str] = mapped_column(String(32))
    entity_id: Mapped[int | None] = mapped_column(Integer)
    details: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)


# --- Expert links (issue 12 item 6): the account that rates as an expert in the dashboard


class ExpertLink(Base):
    """The one account (instructor or admin) that rates as one expert; at most one each way."""

    __tablename__ = "expert_link"

    expert_id: Mapped[int] = mapped_column(
        ForeignKey("expert.id", ondelete="CASCADE"), primary_key=True
    )
    user_id: Mapped[int] = mapped_column(
        ForeignKey("user_account.id", ondelete="CASCADE"), unique=True
    )
    linked_at: Mapped[datetime] = mapped_column(default=utcnow)

    expert: Mapped[Expert] = relationship()
    user: Mapped[User] = relationship()


# ---- site reference versions (issue 12 item 7) -------------------------------------------


class ReanalysisState(enum.StrEnum):
    RUNNING = "running"
    COMPLETE = "complete"
    FAILED = "failed"


class ReferenceReanalysis(Base):
    """An admin's batch re-analysing old trials against one reference version (audited).

    Fits against earlier versions are kept; the batch counts the trials it re-analysed and
    those that failed (``failures``: label -> reason, the first few).
    """

    __tablename__ = "reference_reanalysis"

    id: Mapped[int] = mapped_column(primary_key=True)
    reference_model_id: Mapped[int] = mapped_column(
        ForeignKey("reference_model.id", ondelete="RESTRICT"), index=True
    )
    requested_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("user_account.id", ondelete="SET NULL")
    )
    job_id: Mapped[int | None] = mapped_column(ForeignKey("job.id", ondelete="SET NULL"))
    state: Mapped[ReanalysisState] = mapped_column(str_enum(ReanalysisState))
    n_trials: Mapped[int] = mapped_column(Integer, default=0)
    n_reanalysed: Mapped[int] = mapped_column(Integer, default=0)
    n_failed: Mapped[int] = mapped_column(Integer, default=0)
    failures: Mapped[dict[str, str]] = mapped_column(JSON, default=dict)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    finished_at: Mapped[datetime | None]

    reference_model: Mapped[ReferenceModel] = relationship()


# The tables of the other domains register on the same metadata when this module loads.
from forceskill.storage import (  # noqa: E402, F401
    models_campaigns,
    models_criteria,
    models_governance,
    models_ingest,
    models_jobs,
    models_media,
    models_progression,
    models_robot,
    models_xapi,
)
