"""Jobs over REST: the state, progress, result link and error of long work a POST started."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path
from fastapi.responses import JSONResponse

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.schemas.jobs import JobRead
from forceskill.services import jobs
from forceskill.storage.models import Job

router = APIRouter(prefix="/jobs", tags=["jobs"])
JobId = Annotated[int, Path(ge=1, le=2**63 - 1, description="job id")]
JOB_PATH = "/api/v1/jobs/{job_id}"


def accepted(job: Job) -> JSONResponse:
    """The 202 answer of a POST that started (or found) `job`: the job, with its Location."""
    body = JobRead.model_validate(job).model_dump(mode="json")
    return JSONResponse(body, status_code=202, headers={"Location": JOB_PATH.format(job_id=job.id)})


@router.get("/{job_id}", response_model=JobRead, dependencies=[require_scope("read")])
def read_job(job_id: JobId, principal: CurrentPrincipal, session: DbSession) -> JobRead:
    """A job its caller started (admins: any; instructors: their trainees')."""
    return JobRead.model_validate(jobs.get_job(session, principal, job_id))
