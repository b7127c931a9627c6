"""Shared pieces of the job tests: a committed database per backend and waiting on a job."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path

from sqlalchemy.orm import Session, sessionmaker
from tests.conftest import _drop_postgres_database, new_database_url

from forceskill.storage.engine import make_engine, make_session_factory, transaction
from forceskill.storage.migrate import upgrade
from forceskill.storage.models import Job, JobState

DEADLINE_S = 120.0


def committed_database(kind: str, folder: Path) -> Iterator[sessionmaker[Session]]:
    """A fresh migrated database whose transactions really commit (workers see each other)."""
    url = new_database_url(kind, folder)
    upgrade(url)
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
