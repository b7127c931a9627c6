"""Schemas of cohorts, subjects, experts, ratings and instruments."""

from __future__ import annotations

from datetime import datetime

from pydantic import Field

from forceskill.api.schemas.common import ORMModel, PartialUpdate, StrictInput
from forceskill.storage.models import SubjectRole

CODE_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.-]*$"


class CohortCreate(StrictInput):
    name: str = Field(min_length=1, max_length=120)
    description: str = Field(default="", max_length=5000)


class CohortRead(ORMModel):
    id: int
    name: str
    description: str
    is_reference: bool
    created_at: datetime


class SubjectCreate(StrictInput):
    code: str = Field(min_length=1, max_length=64, pattern=CODE_PATTERN)
    cohort_id: int
    role: SubjectRole = SubjectRole.STUDENT
    user_id: int | None = None


class SubjectUpdate(PartialUpdate):
    NULLABLE = frozenset({"user_id"})

    code: str | None = Field(default=None, min_length=1, max_length=64, pattern=CODE_PATTERN)
    cohort_id: int | None = None
    role: SubjectRole | None = None
    user_id: int | None = None


class SubjectRead(ORMModel):
    id: int
    code: str
    cohort_id: int
    role: SubjectRole
    user_id: int | None
    created_at: datetime


class ExpertCreate(StrictInput):
    code: str = Field(min_length=1, max_length=32, pattern=CODE_PATTERN)
    name: str = Field(min_length=1, max_length=120)


class ExpertUpdate(PartialUpdate):
    name: str = Field(min_length=1, max_length=120)


class ExpertRead(ORMModel):
    id: int
    code: str
    name: str


class RatingCreate(StrictInput):
    expert_id: int
    trial_id: int
    score: float | None = Field(default=None, allow_inf_nan=False)
    scale_min: float = Field(default=0.0, allow_inf_nan=False)
    scale_max: float = Field(default=3.0, allow_inf_nan=False)
    raw_score: float | None = Field(default=None, allow_inf_nan=False)
    raw_scale_max: float | None = Field(default=None, allow_inf_nan=False)
    comment: str = Field(default="", max_length=10000)


class RatingUpdate(PartialUpdate):
    NULLABLE = frozenset({"score"})

    score: float | None = Field(default=None, allow_inf_nan=False)
    comment: str | None = Field(default=None, max_length=10000)


class RatingRead(ORMModel):
    id: int
    expert_id: int
    trial_id: int
    score: float | None
    scale_min: float
    scale_max: float
    raw_score: float | None
    raw_scale_max: float | None
    comment: str


class InstrumentCreate(StrictInput):
    serial: str = Field(min_length=1, max_length=64, pattern=CODE_PATTERN)
    name: str = Field(min_length=1, max_length=120)
    description: str = Field(default="", max_length=5000)


class InstrumentUpdate(PartialUpdate):
    name: str | None = Field(default=None, min_length=1, max_length=120)
    description: str | None = Field(default=None, max_length=5000)


class CalibrationCreate(StrictInput):
    sensitivity_counts_per_n: float = Field(allow_inf_nan=False)
    offset_counts: float = Field(default=0.0, allow_inf_nan=False)
    nonlinearity_pct_fs: float | None = Field(default=None, ge=0, allow_inf_nan=False)
    hysteresis_pct_fs: float | None = Field(default=None, ge=0, allow_inf_nan=False)
    accuracy_pct_fs: float | None = Field(default=None, ge=0, allow_inf_nan=False)
    full_scale_n: float | None = Field(default=None, gt=0, allow_inf_nan=False)


class CalibrationRead(ORMModel):
    id: int
    instrument_id: int
    sensitivity_counts_per_n: float
    offset_counts: float
    nonlinearity_pct_fs: float | None
    hysteresis_pct_fs: float | None
    accuracy_pct_fs: float | None
    full_scale_n: float | None
    created_at: datetime


class InstrumentRead(ORMModel):
    id: int
    serial: str
    name: str
    description: str
    created_at: datetime
    calibrations: list[CalibrationRead]
