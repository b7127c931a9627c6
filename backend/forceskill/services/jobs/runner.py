"""Running one claimed job: its handler, a heartbeat thread, progress, and the recorded outcome.

The embedded worker and the Dramatiq actor both run jobs through `run_claimed`, so a job does
the same thing (and leaves the same row) whichever process runs it.
"""

from __future__ import annotations

import logging
import os
import socket
import threading

from sqlalchemy.orm import Session, sessionmaker

from forceskill.services.errors import DomainError
from forceskill.services.jobs import states
from forceskill.services.jobs.registry import Progress, UnknownJobKind, handler_for
from forceskill.services.jobs.states import JobTiming
from forceskill.storage.engine import transaction
from forceskill.storage.models_jobs import Job, JobState

log = logging.getLogger(__name__)


def worker_name() -> str:
    """This thread's name in the ``job.worker`` column: host, process and thread."""
    name = f"{socket.gethostname()}:{os.getpid()}:{threading.current_thread().name}"
    return name[-64:]


def job_result_url(job_id: int) -> str:
    """Where a job's own result is read when its handler names no resource of its own."""
    return f"/api/v1/jobs/{job_id}/result"


class _Heartbeat:
    """Beats for one running job every heartbeat interval until stopped (or the job is lost)."""

    def __init__(
        self, factory: sessionmaker[Session], job_id: int, worker: str, timing: JobTiming
    ) -> None:
        self._factory, self._job_id, self._worker, self._timing = factory, job_id, worker, timing
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"job-{job_id}-beat", daemon=True)

    def __enter__(self) -> _Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *_exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stop.wait(self._timing.heartbeat_s):
            try:
                with transaction(self._factory) as session:
                    if not states.beat(session, self._job_id, self._worker):
                        return
            except Exception:  # a missed beat is retried at the next interval
                log.exception("heartbeat of job %s failed", self._job_id)


def _progress_reporter(factory: sessionmaker[Session], job_id: int, worker: str) -> Progress:
    """The ``progress(fraction, message)`` a handler calls: stored on the row at once."""

    def progress(fraction: float, message: str) -> None:
        with transaction(factory) as session:
            states.beat(session, job_id, worker, progress=fraction, message=message)

    return progress


def run_claimed(
    factory: sessionmaker[Session], job_id: int, worker: str, timing: JobTiming
) -> JobState | None:
    """Run the job `worker` has just claimed and record its outcome; returns the job's new
    state (queued again after a retryable failure), None if the job was taken from `worker`."""
    with transaction(factory) as session:
        job = session.get_one(Job, job_id)
        kind, params = job.kind, dict(job.params)
    try:
        with _Heartbeat(factory, job_id, worker, timing):
            handler = handler_for(kind)
            result = handler(factory, params, _progress_reporter(factory, job_id, worker))
    except (DomainError, UnknownJobKind) as exc:  # the same input fails the same way again
        return _record_failure(factory, job_id, worker, timing, exc, permanent=True)
    except Exception as exc:
        log.exception("job %s (%s) failed", job_id, kind)
        return _record_failure(factory, job_id, worker, timing, exc, permanent=False)
    result_url = str(result.get("result_url") or job_result_url(job_id))
    with transaction(factory) as session:
        stored = states.succeed(session, job_id, worker, result, result_url)
    return JobState.SUCCEEDED if stored else None


def _record_failure(
    factory: sessionmaker[Session],
    job_id: int,
    worker: str,
    timing: JobTiming,
    exc: BaseException,
    *,
    permanent: bool,
) -> JobState | None:
    error = exc.message if isinstance(exc, DomainError) else f"{type(exc).__name__}: {exc}"
    with transaction(factory) as session:
        return states.fail(session, job_id, worker, error, timing, permanent=permanent)
