"""Schemas of consent and trial videos."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, Field

from forceskill.api.schemas.common import Boolean, Number, StrictInput
from forceskill.services.media.uploads import MAX_OFFSET_S, MAX_SYNC_ERROR_S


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


class SyncSet(StrictInput):
    """How the trial's video maps to its force time."""

    offset_s: Number = Field(
        ge=-MAX_OFFSET_S, le=MAX_OFFSET_S, description="video time (s) at the force's t = 0"
    )
    sync_error_s: Number | None = Field(ge=0, le=MAX_SYNC_ERROR_S, description="s")


class ClockRead(BaseModel):
    server_time_s: float = Field(description="the server's wall clock, seconds since 1970 UTC")


class EventRead(BaseModel):
    """A force event the report seeks the video to: an incision's start, peak or end, or a
    switch of its fitted velocity regime (Viterbi path of the trial's fit)."""

    kind: Literal["start", "peak", "end", "switch"]
    incision: int
    t_s: float = Field(description="trial time, s")
    force_n: float = Field(description="force there, N")
    regime: str | None = Field(description="for a switch: the regime entered (L or U)")


class TimelineRead(BaseModel):
    """The force over trial time, its events, and how many incisions had no place in it."""

    trial_id: int
    placed: int
    unplaced: int = Field(description="incisions without a place in time (uploaded profiles)")
    fitted: bool = Field(description="whether regime switches are shown (the trial is fitted)")
    events: list[EventRead]
    figure: dict[str, Any]
