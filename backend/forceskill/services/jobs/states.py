"""The state transitions of a job row, each one compare-and-set on the row.

Every update names the state (and the worker) it expects, so two workers never both claim a job
and a worker that lost its job (it was taken as dead) cannot overwrite its successor's result.
Portable SQL: the same statements on SQLite and PostgreSQL.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy import and_, or_, select, update
from sqlalchemy.orm import Session

from forceskill.settings import Settings
from forceskill.storage.base import utcnow
from forceskill.storage.models_jobs import Job, JobState

STALE_HEARTBEATS = 3
"""A running job whose heartbeat is older than this many heartbeat intervals is abandoned."""
MAX_BACKOFF_S = 600.0
MAX_MESSAGE = 255
MAX_ERROR = 4000


@dataclass(frozen=True)
class JobTiming:
    """How often a running job beats, when it counts as abandoned, how retries back off."""

    heartbeat_s: float
    backoff_s: float

    @classmethod
    def from_settings(cls, settings: Settings) -> JobTiming:
        return cls(heartbeat_s=settings.job_heartbeat_s, backoff_s=settings.job_retry_backoff_s)

    @property
    def stale_after_s(self) -> float:
        return STALE_HEARTBEATS * self.heartbeat_s

    def stale_before(self, now: datetime) -> datetime:
        return now - timedelta(seconds=self.stale_after_s)

    def backoff(self, attempts: int) -> timedelta:
        """The wait before the retry that follows failed attempt number `attempts` (1, 2, ...)."""
        return timedelta(seconds=min(self.backoff_s * 2 ** max(attempts - 1, 0), MAX_BACKOFF_S))


def _ready(now: datetime) -> Any:
    return and_(Job.state == JobState.QUEUED, or_(Job.run_after.is_(None), Job.run_after <= now))


def _abandoned(stale_before: datetime) -> Any:
    return and_(Job.state == JobState.RUNNING, Job.heartbeat_at < stale_before)


def ready_ids(session: Session, now: datetime, limit: int) -> list[int]:
    """Queued jobs whose back-off has passed, oldest first (a read: no lock taken)."""
    stmt = select(Job.id).where(_ready(now)).order_by(Job.id).limit(limit)
    return list(session.scalars(stmt))


def abandoned_ids(session: Session, stale_before: datetime) -> list[int]:
    """Running jobs whose worker stopped beating before `stale_before` (a read)."""
    return list(session.scalars(select(Job.id).where(_abandoned(stale_before))))


def requeue_abandoned(session: Session, job_ids: list[int], stale_before: datetime) -> int:
    """Queue again those of `job_ids` still abandoned; returns how many."""
    result = session.execute(
        update(Job)
        .where(Job.id.in_(job_ids), _abandoned(stale_before))
        .values(state=JobState.QUEUED, worker=None, message="queued again: its worker stopped")
        .execution_options(synchronize_session=False)
    )
    return result.rowcount


def claim(session: Session, job_id: int, worker: str, now: datetime) -> bool:
    """Mark the queued job `job_id` running on `worker` (one more attempt); False if taken."""
    result = session.execute(
        update(Job)
        .where(Job.id == job_id, _ready(now))
        .values(
            state=JobState.RUNNING,
            worker=worker,
            attempts=Job.attempts + 1,
            heartbeat_at=now,
            started_at=now,
            run_after=None,
            error=None,
            message="running",
        )
        .execution_options(synchronize_session=False)
    )
    return result.rowcount == 1


def refuse_unsent(session: Session, job_id: int, error: str) -> bool:
    """Fail the queued, unclaimed job `job_id` whose message could not be sent (the caller is
    told to submit again; its key then queues it anew). False if a worker already has it."""
    now = utcnow()
    result = session.execute(
        update(Job)
        .where(Job.id == job_id, Job.state == JobState.QUEUED, Job.worker.is_(None))
        .values(state=JobState.FAILED, error=error[:MAX_ERROR], message="not sent", finished_at=now)
        .execution_options(synchronize_session=False)
    )
    return result.rowcount == 1


def _mine(job_id: int, worker: str) -> Any:
    return and_(Job.id == job_id, Job.worker == worker, Job.state == JobState.RUNNING)


def beat(
    session: Session,
    job_id: int,
    worker: str,
    *,
    progress: float | None = None,
    message: str | None = None,
) -> bool:
    """Refresh the heartbeat (and the progress) of a job `worker` runs; False if it lost it."""
    values: dict[str, Any] = {"heartbeat_at": utcnow()}
    if progress is not None:
        values["progress"] = min(max(progress, 0.0), 1.0)
    if message is not None:
        values["message"] = message[:MAX_MESSAGE]
    result = session.execute(
        update(Job)
        .where(_mine(job_id, worker))
        .values(**values)
        .execution_options(synchronize_session=False)
    )
    return result.rowcount == 1


def succeed(
    session: Session, job_id: int, worker: str, result: dict[str, Any], result_url: str
) -> bool:
    """Record the result of a job `worker` ran; False (nothing written) if it lost the job."""
    outcome = session.execute(
        update(Job)
        .where(_mine(job_id, worker))
        .values(
            state=JobState.SUCCEEDED,
            progress=1.0,
            message="done",
            result=result,
            result_url=result_url[:MAX_MESSAGE],
            finished_at=utcnow(),
        )
        .execution_options(synchronize_session=False)
    )
    return outcome.rowcount == 1


def fail(
    session: Session,
    job_id: int,
    worker: str,
    error: str,
    timing: JobTiming,
    *,
    permanent: bool,
) -> JobState | None:
    """Record a failed attempt: queued again after a back-off while attempts remain (and the
    error is not `permanent`), else failed for good. None if `worker` had lost the job."""
    job = session.scalars(select(Job).where(_mine(job_id, worker)).with_for_update()).first()
    if job is None:
        return None
    now = utcnow()
    job.error = error[:MAX_ERROR]
    job.worker = None
    if permanent or job.attempts >= job.max_attempts:
        job.state = JobState.FAILED
        job.message = "failed"
        job.finished_at = now
    else:
        job.state = JobState.QUEUED
        job.run_after = now + timing.backoff(job.attempts)
        job.message = f"attempt {job.attempts} of {job.max_attempts} failed; retrying"
    return job.state
