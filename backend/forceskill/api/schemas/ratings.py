"""Schemas of experts, their ratings, the account linked to an expert and the caller's rating."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from fastapi import Query
from pydantic import BaseModel, Field

from forceskill.api.schemas.common import Integer, Number, ORMModel, PartialUpdate, StrictInput
from forceskill.services.assessment.score_exclusions import ExclusionName
from forceskill.services.validation import CODE_PATTERN, MAX_EXPERT_SCALE, MAX_TEXT

MAX_ID = 2**63 - 1  # database ids are signed 64-bit integers

ExcludeRatings = Annotated[
    ExclusionName | None,
    Query(
        description="leave out a named set of ratings: `thesis_fig_5_13` drops experts A's and "
        "C's ratings of subjects G and I, as the thesis' Fig. 5.13 did (default: none)"
    ),
]


class ExpertCreate(StrictInput):
    code: str = Field(min_length=1, max_length=32, pattern=CODE_PATTERN)
    name: str = Field(min_length=1, max_length=120)
    scale_max: Integer = Field(default=3, ge=1, le=MAX_EXPERT_SCALE, description="0..scale_max")


class ExpertUpdate(PartialUpdate):
    name: str = Field(min_length=1, max_length=120)


class ExpertRead(ORMModel):
    id: int
    code: str
    name: str
    scale_max: int = Field(description="the expert scores whole points 0..scale_max")


class RatingCreate(StrictInput):
    expert_id: Integer = Field(ge=1, le=MAX_ID)
    trial_id: Integer = Field(ge=1, le=MAX_ID)
    score: Number | None = None
    scale_min: Number = 0.0
    scale_max: Number = 3.0
    raw_score: Number | None = None
    raw_scale_max: Number | None = None
    MULTILINE = frozenset({"comment"})
    comment: str = Field(default="", max_length=MAX_TEXT)


class RatingUpdate(PartialUpdate):
    NULLABLE = frozenset({"score"})

    score: Number | None = None
    MULTILINE = frozenset({"comment"})
    comment: str | None = Field(default=None, max_length=MAX_TEXT)


class RatingRead(ORMModel):
    id: int
    expert_id: int
    trial_id: int
    score: float | None = Field(
        description="on scale_min..scale_max (0-3, read by every analysis), not rounded: a "
        "rating given on another scale is raw_score * 3 / raw_scale_max (4 / 5 as 2.4)"
    )
    scale_min: float
    scale_max: float
    raw_score: float | None = Field(description="the score as given on the rater's own scale")
    raw_scale_max: float | None = Field(description="the top of that scale (0..raw_scale_max)")
    comment: str


class ExpertLinkCreate(StrictInput):
    """Which account rates as the expert of the path."""

    user_id: Integer = Field(ge=1, le=MAX_ID)


class ExpertLinkRead(BaseModel):
    expert_id: int
    expert_code: str
    user_id: int
    user_email: str
    user_display_name: str
    linked_at: datetime


class MyRatingPut(StrictInput):
    """The caller's rating of a trial as their linked expert, on that expert's scale."""

    score: Number = Field(description="a whole point 0..the expert's scale_max")
    MULTILINE = frozenset({"comment"})
    comment: str = Field(default="", max_length=MAX_TEXT)


class MyRatingRead(BaseModel):
    """The expert the caller rates as (null if none) and its rating of the trial (null if none).

    ``native_score`` is the rating on the expert's own scale (null where only the 0-3 score of
    an imported rating is known)."""

    expert: ExpertRead | None
    rating: RatingRead | None
    native_score: float | None
