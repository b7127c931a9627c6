"""Schemas of trials, incisions and the export document."""

from __future__ import annotations

from datetime import date, datetime
from typing import Literal

from pydantic import BaseModel, Field

from forceskill.api.schemas.common import (
    Boolean,
    Integer,
    IsoDate,
    Number,
    ORMModel,
    PartialUpdate,
    ReferenceForce,
    SampleRate,
    StrictInput,
)
from forceskill.api.schemas.media import VideoRead
from forceskill.services.validation import MAX_EXPERT_SCALE
from forceskill.storage.models import Side, SubjectRole, Trial, TrialStatus


class TrialCreate(StrictInput):
    subject_id: Integer
    attempt: Integer | None = Field(default=None, ge=1, le=10_000)
    label: str | None = Field(default=None, min_length=1, max_length=64)
    performed_on: IsoDate | None = None
    instrument_id: Integer | None = None
    sample_rate_hz: SampleRate | None = None
    MULTILINE = frozenset({"notes"})
    notes: str = Field(default="", max_length=10000)
    retention_test: Boolean = Field(
        default=False,
        description="a retention test: feedback off, refused (409 retention_too_soon) sooner "
        "than the cohort's retention days after the last practice trial",
    )


class TrialUpdate(PartialUpdate):
    NULLABLE = frozenset({"performed_on", "instrument_id"})

    performed_on: IsoDate | None = None
    instrument_id: Integer | None = None
    MULTILINE = frozenset({"notes"})
    notes: str | None = Field(default=None, max_length=10000)


class TrialRead(ORMModel):
    id: int
    label: str
    subject_id: int
    subject_code: str
    attempt: int
    performed_on: date | None
    instrument_id: int | None
    calibration_id: int | None
    status: TrialStatus
    sample_rate_hz: float
    reference_force_n: float
    calibrated: bool
    notes: str
    incision_count: int
    created_at: datetime


class TrialListItem(TrialRead):
    """A trial in a list, with its video's poster frame (null: no video or no poster)."""

    poster_url: str | None


class TrialDetail(TrialRead):
    """A trial with its video (null when it has none)."""

    video: VideoRead | None


class IncisionRead(ORMModel):
    id: int
    trial_id: int
    index: int
    excision_number: int
    side: Side
    sample_rate_hz: float
    force_n: list[float] | None
    force_normalised: list[float]


class ProfilesUpload(StrictInput):
    """A trial's incision profiles, one list of force samples per incision, in upload order."""

    unit: Literal["newton", "normalised"] = "newton"
    sample_rate_hz: SampleRate | None = None
    profiles: list[list[Number]] = Field(min_length=1, max_length=64)


class ExportCohort(BaseModel):
    name: str = Field(min_length=1, max_length=120)
    description: str = ""
    is_reference: Boolean = False


class ExportSubject(BaseModel):
    code: str = Field(min_length=1, max_length=64)
    role: SubjectRole


class ExportExpert(BaseModel):
    code: str = Field(min_length=1, max_length=32)
    name: str = Field(min_length=1, max_length=120)
    scale_max: Integer = Field(default=3, ge=1, le=MAX_EXPERT_SCALE, description="0..scale_max")


class ExportIncision(BaseModel):
    index: Integer = Field(ge=1)
    excision_number: Integer = Field(ge=1)
    side: Side
    sample_rate_hz: SampleRate
    force_n: list[Number] | None = None
    force_normalised: list[Number] = Field(min_length=2)


class ExportRating(BaseModel):
    expert: str
    score: Number | None = None
    scale_min: Number = 0.0
    scale_max: Number = 3.0
    raw_score: Number | None = None
    raw_scale_max: Number | None = None
    comment: str = ""


class ExportTrial(BaseModel):
    label: str = Field(min_length=1, max_length=64)
    subject: str
    attempt: Integer = Field(ge=1)
    performed_on: IsoDate | None = None
    sample_rate_hz: SampleRate
    reference_force_n: ReferenceForce
    calibrated: Boolean = True
    notes: str = ""
    incisions: list[ExportIncision] = Field(default_factory=list, max_length=64)
    ratings: list[ExportRating] = Field(default_factory=list)


class ExportDocument(BaseModel):
    """A JSON export of trials with their cohort, subjects, experts, forces and ratings."""

    format: Literal["forceskill.export/1"]
    cohort: ExportCohort
    subjects: list[ExportSubject]
    experts: list[ExportExpert]
    trials: list[ExportTrial]


class ImportResult(BaseModel):
    trials: list[TrialRead]


def trial_read(trial: Trial) -> TrialRead:
    """The response view of a trial, with its subject code and incision count."""
    return TrialRead(
        id=trial.id,
        label=trial.label,
        subject_id=trial.subject_id,
        subject_code=trial.subject.code,
        attempt=trial.attempt,
        performed_on=trial.performed_on,
        instrument_id=trial.instrument_id,
        calibration_id=trial.calibration_id,
        status=trial.status,
        sample_rate_hz=trial.sample_rate_hz,
        reference_force_n=trial.reference_force_n,
        calibrated=trial.calibrated,
        notes=trial.notes,
        incision_count=len(trial.incisions),
        created_at=trial.created_at,
    )
