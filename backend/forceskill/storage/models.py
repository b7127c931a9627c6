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
    """One sitting of up to 12 incisions by one subject; the unit of fitting."""

    __tablename__ = "trial"
    __table_args__ = (UniqueConstraint("subject_id", "attempt"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    label: Mapped[str] = mapped_column(String(64), unique=True)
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
    """Raw samples as received, keyed by stream and first sequence number (exactly once)."""

    __tablename__ = "stream_chunk"
    __table_args__ = (UniqueConstraint("stream_id", "first_seq"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trial.id", ondelete="CASCADE"), index=True)
    stream_id: Mapped[str] = mapped_column(String(64))
    first_seq: Mapped[int] = mapped_column(Integer)
    n_samples: Mapped[int] = mapped_column(Integer)
    samples: Mapped[dict[str, Any]] = mapped_column(JSON)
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
    ``provenance`` what it was built from (the shipped cohort, or a site's chosen cohorts).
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


class IngestSource(enum.StrEnum):
    SERIAL = "serial"
    BRIDGE = "bridge"


class IngestState(enum.StrEnum):
    RUNNING = "running"
    STOPPED = "stopped"
    COMPLETE = "complete"
    FAILED = "failed"


class IngestStream(Base):
    """One live recording into a trial: where it came from, how it was calibrated, counters."""

    __tablename__ = "ingest_stream"

    id: Mapped[int] = mapped_column(primary_key=True)
    stream_id: Mapped[str] = mapped_column(String(64), unique=True)
    trial_id: Mapped[int] = mapped_column(ForeignKey("trial.id", ondelete="CASCADE"), index=True)
    user_id: Mapped[int | None] = mapped_column(ForeignKey("user_account.id", ondelete="SET NULL"))
    source: Mapped[IngestSource] = mapped_column(str_enum(IngestSource))
    state: Mapped[IngestState] = mapped_column(str_enum(IngestState))
    port: Mapped[str | None] = mapped_column(String(255))
    protocol: Mapped[str | None] = mapped_column(String(16))
    device_serial: Mapped[str | None] = mapped_column(String(64))
    firmware_version: Mapped[str | None] = mapped_column(String(32))
    calibration_id: Mapped[int | None] = mapped_column(
        ForeignKey("calibration.id", ondelete="SET NULL")
    )
    sensitivity_counts_per_n: Mapped[float] = mapped_column(Float)
    offset_counts: Mapped[float] = mapped_column(Float)
    nominal_calibration: Mapped[bool] = mapped_column(Boolean)
    incision_offset: Mapped[int] = mapped_column(Integer, default=0)
    settings: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    samples: Mapped[int] = mapped_column(Integer, default=0)
    last_seq: Mapped[int | None] = mapped_column(Integer)
    processed_seq: Mapped[int | None] = mapped_column(Integer)
    dropped_samples: Mapped[int] = mapped_column(Integer, default=0)
    crc_errors: Mapped[int] = mapped_column(Integer, default=0)
    malformed: Mapped[int] = mapped_column(Integer, default=0)
    garbage_bytes: Mapped[int] = mapped_column(Integer, default=0)
    reconnects: Mapped[int] = mapped_column(Integer, default=0)
    incisions: Mapped[int] = mapped_column(Integer, default=0)
    warnings: Mapped[list[dict[str, Any]]] = mapped_column(JSON, default=list)
    error: Mapped[str | None] = mapped_column(Text)
    started_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)
    ended_at: Mapped[datetime | None]

    trial: Mapped[Trial] = relationship()
    gaps: Mapped[list[IngestGap]] = relationship(
        back_populates="stream", order_by="IngestGap.first_missing", cascade="all, delete-orphan"
    )


class IngestGap(Base):
    """Samples a stream lost: host sequence numbers first_missing .. first_missing + count - 1."""

    __tablename__ = "ingest_gap"
    __table_args__ = (UniqueConstraint("stream_pk", "first_missing"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    stream_pk: Mapped[int] = mapped_column(ForeignKey("ingest_stream.id", ondelete="CASCADE"))
    first_missing: Mapped[int] = mapped_column(Integer)
    count: Mapped[int] = mapped_column(Integer)
    reason: Mapped[str] = mapped_column(String(32))
    estimated: Mapped[bool] = mapped_column(Boolean, default=False)
    recorded_at: Mapped[datetime] = mapped_column(default=utcnow)

    stream: Mapped[IngestStream] = relationship(back_populates="gaps")


class StudyMode(enum.StrEnum):
    SIMULATED = "simulated"
    ROBOT = "robot"


class StudyStatus(enum.StrEnum):
    ACTIVE = "active"
    COMPLETE = "complete"


class RobotStudy(Base):
    """A Bayesian optimisation of the sawing parameter rho (thesis 6.3.3), resumable.

    ``state`` is the optimiser's whole JSON state, so a restarted server asks what the running
    one would have; the objective and the reference model it is computed on are fixed at creation.
    """

    __tablename__ = "robot_study"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(120))
    mode: Mapped[StudyMode] = mapped_column(str_enum(StudyMode))
    status: Mapped[StudyStatus] = mapped_column(str_enum(StudyStatus))
    objective: Mapped[str] = mapped_column(String(16))
    target: Mapped[str] = mapped_column(String(64))
    objective_spec: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    settings: Mapped[dict[str, Any]] = mapped_column(JSON)
    state: Mapped[dict[str, Any]] = mapped_column(JSON)
    seed: Mapped[int] = mapped_column(Integer)
    owner_id: Mapped[int | None] = mapped_column(
        ForeignKey("user_account.id", ondelete="SET NULL"), index=True
    )
    subject_id: Mapped[int | None] = mapped_column(ForeignKey("subject.id", ondelete="SET NULL"))
    reference_model_id: Mapped[int] = mapped_column(
        ForeignKey("reference_model.id", ondelete="RESTRICT")
    )
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)

    reference_model: Mapped[ReferenceModel] = relationship()
    observations: Mapped[list[RobotObservation]] = relationship(
        back_populates="study", order_by="RobotObservation.iteration", cascade="all, delete-orphan"
    )


class RobotObservation(Base):
    """One told result of a study: rho, the objective value and what it was computed from."""

    __tablename__ = "robot_observation"
    __table_args__ = (UniqueConstraint("study_id", "iteration"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[int] = mapped_column(ForeignKey("robot_study.id", ondelete="CASCADE"))
    iteration: Mapped[int] = mapped_column(Integer)
    rho: Mapped[float] = mapped_column(Float)
    value: Mapped[float] = mapped_column(Float)
    source: Mapped[str] = mapped_column(String(16))
    simulated: Mapped[bool] = mapped_column(Boolean, default=False)
    unit: Mapped[str | None] = mapped_column(String(16))
    reference_force_n: Mapped[float | None] = mapped_column(Float)
    sample_rate_hz: Mapped[float | None] = mapped_column(Float)
    profiles: Mapped[list[Any] | None] = mapped_column(JSON)
    coordinates: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)

    study: Mapped[RobotStudy] = relationship(back_populates="observations")


class RobotDemonstration(Base):
    """An uploaded (or generated) blade pose demonstration for the DMP experiments.

    ``samples`` holds ``t`` (s), ``positions`` (m) and scalar-last unit ``quaternions``.
    """

    __tablename__ = "robot_demonstration"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(120))
    source: Mapped[str] = mapped_column(String(16))
    owner_id: Mapped[int | None] = mapped_column(
        ForeignKey("user_account.id", ondelete="SET NULL"), index=True
    )
    n_samples: Mapped[int] = mapped_column(Integer)
    duration_s: Mapped[float] = mapped_column(Float)
    samples: Mapped[dict[str, Any]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


# --- Jobs (issue 13): long work run off the request path, by the in-process or a Dramatiq worker


class JobState(enum.StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"


class Job(Base):
    """One unit of long work (a fit, a simulation), idempotent on ``key``, with its progress.

    ``heartbeat_at`` is refreshed while a worker runs it, so a dead worker's job is requeued;
    ``run_after`` delays a retry (exponential back-off). Its creator sees it, and whoever may
    read ``subject_id`` (the subject whose data it works on, if any).
    """

    __tablename__ = "job"

    id: Mapped[int] = mapped_column(primary_key=True)
    kind: Mapped[str] = mapped_column(String(64))
    key: Mapped[str] = mapped_column(String(255), unique=True)
    state: Mapped[JobState] = mapped_column(str_enum(JobState), index=True)
    params: Mapped[dict[str, Any]] = mapped_column(JSON)
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    message: Mapped[str] = mapped_column(String(255), default="")
    result: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    result_url: Mapped[str | None] = mapped_column(String(255))
    error: Mapped[str | None] = mapped_column(Text)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    max_attempts: Mapped[int] = mapped_column(Integer)
    owner_id: Mapped[int | None] = mapped_column(
        ForeignKey("user_account.id", ondelete="SET NULL"), index=True
    )
    subject_id: Mapped[int | None] = mapped_column(
        ForeignKey("subject.id", ondelete="CASCADE"), index=True
    )
    worker: Mapped[str | None] = mapped_column(String(64))
    run_after: Mapped[datetime | None]
    heartbeat_at: Mapped[datetime | None]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None]
    finished_at: Mapped[datetime | None]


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


# --- Ingest leases (issue 13 item 4): one server process analyses a bridge stream at a time


class IngestLease(Base):
    """Which server process analyses a stream's stored batches, and until when.

    Taken and renewed by one conditional UPDATE (free, expired or already held by the caller),
    so two processes never analyse one stream at once; a dead holder's lease expires and
    another process takes it over (``takeovers`` counts those hand-overs).
    """

    __tablename__ = "ingest_lease"

    stream_pk: Mapped[int] = mapped_column(
        ForeignKey("ingest_stream.id", ondelete="CASCADE"), primary_key=True
    )
    owner: Mapped[str | None] = mapped_column(String(64))
    expires_at: Mapped[datetime | None]
    takeovers: Mapped[int] = mapped_column(Integer, default=0)
