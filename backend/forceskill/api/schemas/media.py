"""Schemas of consent and trial videos."""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, Field

from forceskill.api.schemas.common import Boolean, StrictInput


class ConsentSet(StrictInput):
    """A subject's consent to video and, separately, to research use."""

    video: Boolean
    research: Boolean


class ConsentRead(BaseModel):
    subject_id: int
    video: bool
    research: bool
    recorded_by_id: int | None = Field(description="the account that recorded it")
    recorded_by_email: str | None
    recorded_at: datetime | None = Field(description="null: never recorded (neither given)")


class VideoRead(BaseModel):
    """A trial's stored video, its probe and its sync with the force."""

    url: str = Field(description="served with HTTP Range, under the trial's access rules")
    poster_url: str | None
    content_type: str
    duration_s: float = Field(description="s")
    frame_count: int
    offset_s: float = Field(description="video time (s) at the trial's force t = 0")
    sync_error_s: float | None = Field(description="estimated error of offset_s, s")
    bytes: int
