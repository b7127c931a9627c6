"""The job resource: what a 202 answer carries and ``GET /api/v1/jobs/{id}`` returns."""

from __future__ import annotations

from datetime import datetime

from pydantic import Field

from forceskill.api.schemas.common import ORMModel
from forceskill.storage.models_jobs import JobState


class JobRead(ORMModel):
    """A job's state and progress; ``result_url`` links the finished result, ``error`` the
    last failure."""

    id: int
    kind: str
    state: JobState
    progress: float = Field(ge=0.0, le=1.0)
    message: str
    result_url: str | None
    error: str | None
    attempts: int
    created_at: datetime
    finished_at: datetime | None
