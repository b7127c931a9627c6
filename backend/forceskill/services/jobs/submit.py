"""Submitting jobs, idempotent on their key, and reading them back as their caller may.

A new job is announced to the configured dispatcher (the embedded worker's wake-up, or a
Dramatiq message carrying only the job id) only AFTER the submitting transaction commits, so a
worker never looks for a job that is not (yet, or ever) in the table. A dispatcher that cannot
send (the broker is down) fails the row and raises a 503 out of the commit: the job never
claims to be queued with no message on its way.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from sqlalchemy import event, or_, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, SessionTransaction, sessionmaker

from forceskill.services.accounts.access import Principal, missing, subject_visibility
from forceskill.services.errors import InvalidInput, ServiceUnavailable
from forceskill.storage.models import Subject, UserRole
from forceskill.storage.models_jobs import Job, JobState

DEFAULT_MAX_ATTEMPTS = 3
MAX_KEY_LENGTH = 255
DISPATCHER_INFO = "job_dispatcher"
"""Key of the session-factory ``info`` entry holding the ``(job_id) -> None`` dispatcher."""
_PENDING_INFO = "jobs_to_dispatch"
_REFUSED_INFO = "job_dispatch_refused"

Dispatcher = Callable[[int], None]


def install_dispatcher(factory: sessionmaker[Session], dispatcher: Dispatcher | None) -> None:
    """Make every session of `factory` announce its committed new jobs to `dispatcher`."""
    info = dict(factory.kw.get("info") or {})
    info[DISPATCHER_INFO] = dispatcher
    factory.configure(info=info)


def _dispatch_after_commit(session: Session) -> None:
    """Announce every job the commit stored; a dispatcher's refusal (the broker is down) is
    kept for :func:`_raise_refusal`, once all were tried (none is left unannounced)."""
    pending: list[int] = session.info.pop(_PENDING_INFO, [])
    dispatcher: Dispatcher | None = session.info.get(DISPATCHER_INFO)
    if dispatcher is None:
        return
    for job_id in pending:
        try:
            dispatcher(job_id)
        except ServiceUnavailable as exc:
            session.info.setdefault(_REFUSED_INFO, exc)


def _raise_refusal(session: Session, transaction: SessionTransaction) -> None:
    """Raise a dispatcher's refusal out of ``commit`` once the committed transaction is closed
    (raised from ``after_commit`` it would leave the session half-committed)."""
    if transaction.parent is None and _REFUSED_INFO in session.info:
        raise session.info.pop(_REFUSED_INFO)


def _forget_after_rollback(session: Session, _previous: SessionTransaction) -> None:
    if not session.in_transaction():  # the whole unit of work, not a savepoint, rolled back
        session.info.pop(_PENDING_INFO, None)


def _announce_after_commit(session: Session, job: Job) -> None:
    session.flush()
    session.info.setdefault(_PENDING_INFO, []).append(job.id)
    if not event.contains(session, "after_commit", _dispatch_after_commit):
        event.listen(session, "after_commit", _dispatch_after_commit)
        event.listen(session, "after_transaction_end", _raise_refusal)
        event.listen(session, "after_soft_rollback", _forget_after_rollback)


def _requeue_for_retry(job: Job) -> None:
    job.state = JobState.QUEUED
    job.attempts = 0
    job.error = None
    job.progress = 0.0
    job.message = "queued again"
    job.worker = None
    job.run_after = None
    job.heartbeat_at = None
    job.started_at = None
    job.finished_at = None


def submit_job(
    session: Session,
    *,
    kind: str,
    key: str,
    params: dict[str, Any],
    principal: Principal | None,
    subject_id: int | None = None,
    retry: bool = False,
    max_attempts: int = DEFAULT_MAX_ATTEMPTS,
) -> Job:
    """The job of `key`: the existing one if any (queued again if it failed for good and
    `retry`), else a new queued job of `kind` owned by `principal` (None: the system).

    `subject_id` names the subject whose data the job works on: whoever may read that subject
    sees the job too (a fit asked by the system or an instructor is seen by the trainee).
    """
    if not key or len(key) > MAX_KEY_LENGTH:
        raise InvalidInput(f"a job key has 1 to {MAX_KEY_LENGTH} characters")
    existing = session.scalar(select(Job).where(Job.key == key))
    if existing is None:
        job = Job(
            kind=kind,
            key=key,
            state=JobState.QUEUED,
            params=params,
            progress=0.0,
            message="queued",
            attempts=0,
            max_attempts=max_attempts,
            owner_id=principal.user.id if principal is not None else None,
            subject_id=subject_id,
        )
        try:
            with session.begin_nested():
                session.add(job)
        except IntegrityError:  # a concurrent submit of the same key won the insert
            existing = session.scalars(select(Job).where(Job.key == key)).one()
        else:
            _announce_after_commit(session, job)
            return job
    if existing.state is JobState.FAILED and retry:
        _requeue_for_retry(existing)
        _announce_after_commit(session, existing)
    return existing


def can_see_job(session: Session, principal: Principal, job: Job) -> bool:
    """Admins and its creator see a job, and whoever may read its subject, or the subject of
    its creator (an instructor sees the jobs of the trainees of their cohorts)."""
    if principal.role is UserRole.ADMIN or job.owner_id == principal.user.id:
        return True
    subjects = [Subject.id == job.subject_id] if job.subject_id is not None else []
    if job.owner_id is not None:
        subjects.append(Subject.user_id == job.owner_id)
    if not subjects:
        return False
    visible = select(Subject.id).where(or_(*subjects), subject_visibility(principal)).limit(1)
    return session.scalar(visible) is not None


def get_job(session: Session, principal: Principal, job_id: int) -> Job:
    """The job `job_id` if the caller may see it, else the same 404 as a missing one."""
    job = session.get(Job, job_id)
    if job is None or not can_see_job(session, principal, job):
        raise missing("job", job_id)
    return job
