"""Shared pieces of the job tests: a committed database per backend and waiting on a job."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session, sessionmaker
from tests.conftest import _drop_postgres_database, new_migrated_database_url

from forceskill.api.schemas.jobs import JobRead
from forceskill.services.jobs.embedded import run_ready_jobs
from forceskill.services.jobs.states import JobTiming
from forceskill.storage.engine import make_engine, make_session_factory, transaction
from forceskill.storage.models_jobs import Job, JobState

DEADLINE_S = 120.0
TEST_TIMING = JobTiming(heartbeat_s=1.0, backoff_s=0.05)
IN_THREAD_TIMING = JobTiming(heartbeat_s=3600.0, backoff_s=0.05)
"""For jobs run in the test's thread on the shared test app's one connection: a heartbeat
thread would use that connection at the same time as the job (their savepoints interleave and
one fails), so such a job never beats; nothing else could claim it meanwhile."""


def committed_database(kind: str, folder: Path) -> Iterator[sessionmaker[Session]]:
    """A fresh migrated database whose transactions really commit (workers see each other)."""
    url = new_migrated_database_url(kind, folder)
    engine = make_engine(url)
    try:
        yield make_session_factory(engine)
    finally:
        engine.dispose()
        if kind == "postgres":
            _drop_postgres_database(url)


def job_row(factory: sessionmaker[Session], job_id: int) -> Job:
    with transaction(factory) as session:
        return session.get_one(Job, job_id)


def wait_for(
    factory: sessionmaker[Session], job_id: int, done: Callable[[Job], bool], what: str
) -> Job:
    """Poll the job row until `done` holds (a generous deadline, never a timing assertion)."""
    deadline = time.monotonic() + DEADLINE_S
    while time.monotonic() < deadline:
        job = job_row(factory, job_id)
        if done(job):
            return job
        time.sleep(0.05)
    raise AssertionError(f"job {job_id} never became {what}: {job_row(factory, job_id).state}")


def finished(job: Job) -> bool:
    return job.state in (JobState.SUCCEEDED, JobState.FAILED)


def finish_job(app: Any, response: Any) -> dict[str, Any]:
    """The finished job of a 202 answer of `app`'s test client, run in this thread.

    The shared test app binds every session to one rolled-back connection, which a worker
    thread must not share: the jobs it submits are run here instead, by the same code.
    """
    assert response.status_code == 202, response.text
    job = response.json()
    assert response.headers["Location"] == f"/api/v1/jobs/{job['id']}"
    run_ready_jobs(app.state.session_factory, IN_THREAD_TIMING)
    return job_row_json(app, job["id"])


def job_row_json(app: Any, job_id: int) -> dict[str, Any]:
    """The job resource as `JobRead` serialises it (read from the app's session factory)."""
    return JobRead.model_validate(job_row(app.state.session_factory, job_id)).model_dump(
        mode="json"
    )
