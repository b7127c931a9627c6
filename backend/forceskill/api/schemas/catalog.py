"""Schemas of cohorts, subjects and instruments (experts and ratings: ``schemas.ratings``)."""

from __future__ import annotations

import math
from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, Field, model_validator

from forceskill.api.schemas.common import (
    Boolean,
    Integer,
    Number,
    ORMModel,
    PartialUpdate,
    StrictInput,
)
from forceskill.instrument.calibration import (
    OFFSET_LIMIT,
    SENSITIVITY_MAX,
    SENSITIVITY_MIN,
    THESIS_MASSES_KG,
)
from forceskill.services.instruments.calibration import source_of
from forceskill.services.validation import CODE_PATTERN
from forceskill.storage.models import Calibration as CalibrationRow
from forceskill.storage.models import SubjectRole


class CohortCreate(StrictInput):
    name: str = Field(min_length=1, max_length=120)
    MULTILINE = frozenset({"description"})
    description: str = Field(default="", max_length=5000)


class CohortRead(ORMModel):
    id: int
    name: str
    description: str
    is_reference: bool
    created_at: datetime


class SubjectCreate(StrictInput):
    code: str = Field(min_length=1, max_length=64, pattern=CODE_PATTERN)
    cohort_id: Integer
    role: SubjectRole = SubjectRole.STUDENT
    user_id: Integer | None = None


class SubjectUpdate(PartialUpdate):
    NULLABLE = frozenset({"user_id", "force_alarm_n"})

    code: str | None = Field(default=None, min_length=1, max_length=64, pattern=CODE_PATTERN)
    cohort_id: Integer | None = None
    role: SubjectRole | None = None
    user_id: Integer | None = None
    force_alarm_n: Number | None = Field(
        default=None, gt=0, le=100, allow_inf_nan=False, description="live force alarm, N"
    )


class SubjectRead(ORMModel):
    id: int
    code: str
    cohort_id: int
    role: SubjectRole
    user_id: int | None
    force_alarm_n: float | None
    created_at: datetime


class InstrumentCreate(StrictInput):
    serial: str = Field(min_length=1, max_length=64, pattern=CODE_PATTERN)
    name: str = Field(min_length=1, max_length=120)
    MULTILINE = frozenset({"description"})
    description: str = Field(default="", max_length=5000)


class InstrumentUpdate(PartialUpdate):
    name: str | None = Field(default=None, min_length=1, max_length=120)
    MULTILINE = frozenset({"description"})
    description: str | None = Field(default=None, max_length=5000)


class CalibrationCreate(StrictInput):
    sensitivity_counts_per_n: Number = Field(
        ge=SENSITIVITY_MIN,
        le=SENSITIVITY_MAX,
        allow_inf_nan=False,
        description="counts per newton; the physically plausible range of this scalpel "
        "(thesis unit: 3,752)",
    )
    offset_counts: Number = Field(default=0.0, gt=-OFFSET_LIMIT, lt=OFFSET_LIMIT)
    nonlinearity_pct_fs: Number | None = Field(default=None, ge=0)
    hysteresis_pct_fs: Number | None = Field(default=None, ge=0)
    accuracy_pct_fs: Number | None = Field(default=None, ge=0)
    full_scale_n: Number | None = Field(default=None, gt=0)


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
    source: Literal["operator", "simulated", "manual"] = Field(
        default="manual",
        description="Where the numbers came from: an operator's load test, a simulated load "
        "test (demo, no scalpel attached) or values typed in",
    )

    @model_validator(mode="before")
    @classmethod
    def _source_from_load_test(cls, data: Any) -> Any:
        if isinstance(data, CalibrationRow):
            columns = {f: getattr(data, f) for f in cls.model_fields if hasattr(data, f)}
            return columns | {"source": source_of(data)}
        return data


class InstrumentRead(ORMModel):
    id: int
    serial: str
    name: str
    description: str
    created_at: datetime
    calibrations: list[CalibrationRead]


class LoadStepReadings(StrictInput):
    """The readings taken at one step of the plan, in counts."""

    mass_kg: Number = Field(ge=0, le=1000)
    direction: Literal["loading", "unloading"]
    readings: list[Number] = Field(min_length=2, max_length=1000)

    @model_validator(mode="after")
    def _finite(self) -> LoadStepReadings:
        if not all(math.isfinite(r) for r in self.readings):
            raise ValueError("readings must be finite numbers of counts")
        return self


class LoadTestSettings(StrictInput):
    """The plan of a load test: cumulative masses on the blade and readings per step."""

    masses_kg: list[Number] = Field(
        default_factory=lambda: list(THESIS_MASSES_KG), min_length=2, max_length=50
    )
    readings_per_step: Integer = Field(default=10, ge=2, le=1000)
    unload: Boolean = True

    @model_validator(mode="after")
    def _finite_masses(self) -> LoadTestSettings:
        if not all(math.isfinite(m) and 0 <= m <= 1000 for m in self.masses_kg):
            raise ValueError("masses must be finite numbers of kilograms between 0 and 1000")
        return self


class LoadTestCreate(LoadTestSettings):
    """A finished load test: the plan it followed and the readings of every step in order."""

    steps: list[LoadStepReadings] = Field(min_length=2, max_length=100)
    source: Literal["operator", "simulated"] = "operator"
    MULTILINE = frozenset({"note"})
    note: str = Field(default="", max_length=2000)


class PlannedStepRead(BaseModel):
    number: int
    mass_kg: float
    load_n: float
    direction: Literal["loading", "unloading"]
    readings_needed: int


class LoadTestPlanRead(BaseModel):
    masses_kg: list[float]
    readings_per_step: int
    unload: bool
    steps: list[PlannedStepRead]


class SimulatedLoadTestRead(LoadTestPlanRead):
    """Readings of a simulated unit for every planned step (demo only: no scalpel attached)."""

    simulated: Literal[True] = True
    readings: list[LoadStepReadings]


class CalibrationReportRead(BaseModel):
    """The unit's characterisation from its load test, percentages of full-scale output."""

    full_scale_n: float
    nonlinearity_pct_fs: float
    hysteresis_pct_fs: float | None
    accuracy_pct_fs: float
    rms_error_n: float
    loads_n: list[float]
    residuals_counts: list[float]
    n_readings: int


class LoadTestRead(CalibrationRead):
    """The calibration fitted from a load test, with its report and its plot."""

    report: CalibrationReportRead
    figure: dict[str, Any] = Field(
        description="Plotly figure JSON: readings against load (N), the fitted line, loading "
        "and unloading means (hysteresis) and residuals (counts)"
    )
