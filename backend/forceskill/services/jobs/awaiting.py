"""Waiting for a job from the code that submitted it (the ingest's completion of a trial).

Where no job runtime serves the session factory (no dispatcher installed: a bare ingest
registry, a script), the waiting thread claims the job and runs it itself, so the work is still
a tracked, exactly-once job and never runs twice at once.
"""

from __future__ import annotations

import time

from sqlalchemy.orm import Session, sessionmaker

from forceskill.services.jobs import states
from forceskill.services.jobs.runner import run_claimed, worker_name
from forceskill.services.jobs.states import JobTiming
from forceskill.services.jobs.submit import DISPATCHER_INFO
from forceskill.storage.base import utcnow
from forceskill.storage.engine import read_transaction, transaction
from forceskill.storage.models_jobs import Job, JobState

POLL_S = 0.25
STANDALONE_TIMING = JobTiming(heartbeat_s=5.0, backoff_s=2.0)
"""The timing of jobs run by a waiting thread (no settings reach it; the defaults')."""


class JobWaitTimeout(TimeoutError):
    """The job did not finish within the wait."""


def _served(factory: sessionmaker[Session]) -> bool:
    return (factory.kw.get("info") or {}).get(DISPATCHER_INFO) is not None


def await_job(factory: sessionmaker[Session], job_id: int, *, timeout_s: float) -> Job:
    """The job `job_id` once it succeeded or failed (run here if no runtime serves `factory`)."""
    run_here = not _served(factory)
    deadline = time.monotonic() + timeout_s
    worker = worker_name()
    while time.monotonic() < deadline:
        with read_transaction(factory) as session:
            job = session.get_one(Job, job_id)
        if job.state in (JobState.SUCCEEDED, JobState.FAILED):
            return job
        if run_here:
            with transaction(factory) as session:
                claimed = states.claim(session, job_id, worker, utcnow())
            if claimed:
                run_claimed(factory, job_id, worker, STANDALONE_TIMING)
                continue
        time.sleep(POLL_S)
    raise JobWaitTimeout(f"job {job_id} did not finish within {timeout_s:.0f} s")
