"""Schemas of the retention policy, legal holds and erasure."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from pydantic import BaseModel, Field

from forceskill.api.schemas.common import Integer, PlainText, StrictInput
from forceskill.storage.models_governance import MAX_DAYS

Days = Annotated[Integer, Field(ge=1, le=MAX_DAYS, description="days")]


class RetentionSet(StrictInput):
    """The whole policy: days each kind is kept after its trial's creation (audit rows: after
    they were written); null keeps it."""

    trials_days: Days | None
    samples_days: Days | None
    videos_days: Days | None
    audit_days: Days | None


class RetentionRead(BaseModel):
    trials_days: int | None
    samples_days: int | None
    videos_days: int | None
    audit_days: int | None
    stored: bool = Field(
        description="false: no admin has set a policy yet; videos follow "
        "FORCESKILL_VIDEO_RETENTION_DAYS and nothing else is deleted for age"
    )
    updated_by_id: int | None
    updated_at: datetime | None


class HoldSet(StrictInput):
    reason: PlainText = Field(min_length=1, max_length=200)


class HoldRead(BaseModel):
    subject_id: int
    held: bool
    reason: str | None
    set_by_id: int | None
    set_at: datetime | None


class EraseRequest(StrictInput):
    confirm_code: str = Field(
        min_length=1, max_length=64, description="the subject's code, repeated exactly"
    )


class ErasedRead(BaseModel):
    """What the erasure removed, in counts."""

    trials: int
    sample_chunks: int
    videos: int
    ratings: int
    campaign_ratings: int
    pending_statements: int = Field(description="xAPI statements that will never be sent")
    account: bool = Field(description="whether their trainee account was removed")
    audit_rows_scrubbed: int
    texts_scrubbed: int
