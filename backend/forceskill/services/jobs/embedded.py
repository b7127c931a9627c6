"""The in-process job worker of the embedded deployment (no ``FORCESKILL_BROKER_URL``).

Threads poll the job table, claim a ready job atomically and run it; a submit in this process
wakes them at once. Looking for work is a read (a WAL reader on SQLite, no lock), so an idle
worker never takes the write lock. Jobs left running by a dead process are queued again once
their heartbeat is stale: at start-up and then every few heartbeats.
"""

from __future__ import annotations

import logging
import threading

from sqlalchemy.orm import Session, sessionmaker

from forceskill.services.jobs import states
from forceskill.services.jobs.registry import load_handlers
from forceskill.services.jobs.runner import run_claimed, worker_name
from forceskill.services.jobs.states import JobTiming
from forceskill.storage.base import utcnow
from forceskill.storage.engine import read_transaction, transaction

log = logging.getLogger(__name__)
CLAIM_CANDIDATES = 8


def requeue_abandoned_jobs(factory: sessionmaker[Session], timing: JobTiming) -> int:
    """Queue again the running jobs whose worker stopped beating; returns how many."""
    stale_before = timing.stale_before(utcnow())
    with read_transaction(factory) as session:
        abandoned = states.abandoned_ids(session, stale_before)
    if not abandoned:
        return 0
    with transaction(factory) as session:
        return states.requeue_abandoned(session, abandoned, stale_before)


def claim_next(factory: sessionmaker[Session], worker: str) -> int | None:
    """Claim the oldest ready job for `worker`, if any; returns its id."""
    now = utcnow()
    with read_transaction(factory) as session:
        candidates = states.ready_ids(session, now, CLAIM_CANDIDATES)
    for job_id in candidates:
        with transaction(factory) as session:
            if states.claim(session, job_id, worker, now):
                return job_id
    return None


def run_ready_jobs(factory: sessionmaker[Session], timing: JobTiming) -> int:
    """Claim and run ready jobs in this thread until none is left; returns how many ran."""
    ran = 0
    worker = worker_name()
    while (job_id := claim_next(factory, worker)) is not None:
        run_claimed(factory, job_id, worker, timing)
        ran += 1
    return ran


class EmbeddedWorker:
    """Worker threads running the jobs of this database inside the server process."""

    def __init__(self, factory: sessionmaker[Session], timing: JobTiming, threads: int = 1) -> None:
        self._factory, self._timing = factory, timing
        self._wake = threading.Event()
        self._stopping = threading.Event()
        self._threads = [
            threading.Thread(target=self._loop, name=f"job-worker-{n}", daemon=True)
            for n in range(threads)
        ]

    def start(self) -> None:
        """Queue again what a dead process left running, then start the threads."""
        load_handlers()
        requeue_abandoned_jobs(self._factory, self._timing)
        for thread in self._threads:
            thread.start()

    def wake(self, _job_id: int) -> None:
        """A job was committed in this process: look for work now (the dispatcher)."""
        self._wake.set()

    def stop(self, timeout: float) -> None:
        """Stop after the running jobs finish (at most `timeout` s each; a job still running
        then is redone after its heartbeat goes stale)."""
        self._stopping.set()
        self._wake.set()
        for thread in self._threads:
            if thread.is_alive():
                thread.join(timeout)

    def _loop(self) -> None:
        idle_polls = 0
        while not self._stopping.is_set():
            self._wake.clear()
            try:
                ran = run_ready_jobs(self._factory, self._timing)
                idle_polls = 0 if ran else idle_polls + 1
                if idle_polls % states.STALE_HEARTBEATS == 0:
                    requeue_abandoned_jobs(self._factory, self._timing)
            except Exception:  # the database was unreachable: try again at the next poll
                log.exception("the job worker failed to poll")
            self._wake.wait(self._timing.heartbeat_s)
