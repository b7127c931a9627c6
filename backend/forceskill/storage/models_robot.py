"""The tables of the robot lab: rho studies, their observations and DMP demonstrations."""

from __future__ import annotations

import enum
from datetime import datetime
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    Float,
    ForeignKey,
    Integer,
    String,
    UniqueConstraint,
)
from sqlalchemy.orm import Mapped, mapped_column, relationship

from forceskill.storage.base import Base, str_enum, utcnow
from forceskill.storage.models import ReferenceModel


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
