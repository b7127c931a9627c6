"""Jobs over REST: the state, progress, result link and error of long work a POST started.

The router's lifespan starts this process's job runtime (the embedded worker, or the sending
side of the Dramatiq queue) and stops it when the server stops.
"""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, FastAPI, Path
from fastapi.responses import JSONResponse
from starlette.concurrency import run_in_threadpool

from forceskill.api.deps import CurrentPrincipal, DbSession, require_scope
from forceskill.api.job_results import read_result
from forceskill.api.schemas.jobs import JobRead
from forceskill.services import jobs
from forceskill.services.errors import Conflict
from forceskill.services.jobs.runtime import start_job_runtime
from forceskill.storage.models_jobs import Job, JobState

JOB_PATH = "/api/v1/jobs/{job_id}"
STOP_TIMEOUT_S = 30.0


@contextlib.asynccontextmanager
async def _lifespan(app: FastAPI) -> AsyncIterator[None]:
    state = app.state
    runtime = await run_in_threadpool(
        start_job_runtime, state.settings, state.engine, state.session_factory
    )
    try:
        yield
    finally:
        await run_in_threadpool(runtime.stop, STOP_TIMEOUT_S)


router = APIRouter(prefix="/jobs", tags=["jobs"], lifespan=_lifespan)
JobId = Annotated[int, Path(ge=1, le=2**63 - 1, description="job id")]


def accepted(job: Job) -> JSONResponse:
    """The 202 answer of a POST that started (or found) `job`: the job, with its Location."""
    body = JobRead.model_validate(job).model_dump(mode="json")
    return JSONResponse(body, status_code=202, headers={"Location": JOB_PATH.format(job_id=job.id)})


@router.get("/{job_id}", response_model=JobRead, dependencies=[require_scope("read")])
def read_job(job_id: JobId, principal: CurrentPrincipal, session: DbSession) -> JobRead:
    """A job its caller started (admins: any; instructors: their trainees')."""
    return JobRead.model_validate(jobs.get_job(session, principal, job_id))


@router.get("/{job_id}/result", response_model=dict[str, Any], dependencies=[require_scope("read")])
def read_job_result(job_id: JobId, principal: CurrentPrincipal, session: DbSession) -> Any:
    """What a succeeded job computed, for the kinds whose result is not stored elsewhere."""
    job = jobs.get_job(session, principal, job_id)
    if job.state is not JobState.SUCCEEDED or job.result is None:
        raise Conflict(f"job {job_id} has no result: it is {job.state.value}")
    return read_result(session, principal, job.kind, job.result)
