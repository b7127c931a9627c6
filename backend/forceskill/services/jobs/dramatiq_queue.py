"""Scale-out jobs on Dramatiq's RedisBroker: the message carries only the job id.

The row stays the truth: the actor claims the job on the row (compare-and-set) and records the
outcome there, so a redelivered or duplicate message never runs a job twice at once nor redoes a
finished one. Dramatiq delivers at least once: a fetched message sits in the worker's ack set
until acked, and broker "maintenance" (run by a random ``maintenance_chance`` per million Redis
commands, every poll of every worker being a command) moves the unacked messages of workers
whose broker heartbeat is older than ``heartbeat_timeout`` back to their queue. Both are set
from ``job_heartbeat_s``, so a SIGKILLed worker's job is picked up by another within a few
heartbeats (plus one poll).
"""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import dramatiq
from dramatiq.brokers.redis import RedisBroker
from dramatiq.middleware import AgeLimit, Retries, ShutdownNotifications, TimeLimit
from sqlalchemy.orm import Session, sessionmaker

from forceskill.services.broker import broker_down, redis_client
from forceskill.services.jobs import states
from forceskill.services.jobs.embedded import requeue_abandoned_jobs
from forceskill.services.jobs.registry import load_handlers
from forceskill.services.jobs.runner import run_claimed, worker_name
from forceskill.services.jobs.states import JobTiming
from forceskill.settings import Settings
from forceskill.storage.base import utcnow
from forceskill.storage.engine import (
    make_engine,
    make_session_factory,
    read_transaction,
    transaction,
)
from forceskill.storage.models_jobs import Job, JobState

log = logging.getLogger(__name__)

QUEUE = "jobs"
ACTOR = "forceskill_job"
MAINTENANCE_CHANCE = 100_000
"""Per million broker commands: a tenth of the polls look for dead workers' messages."""
MAX_MESSAGE_RETRIES = 50
"""Dramatiq's own bound; the row's ``max_attempts`` decides a job's real number of attempts."""
TIME_LIMIT_MS = 60 * 60 * 1000


UNSENT = "not sent to the job workers: the broker (Redis) was unavailable; submit it again"
"""The error of a job whose message could not be sent at submission."""


@dataclass(frozen=True)
class JobQueue:
    """The broker, the job actor and what it needs to run a job."""

    broker: RedisBroker
    actor: dramatiq.Actor[[int], None]
    timing: JobTiming
    factory: sessionmaker[Session]

    def send(self, job_id: int) -> None:
        """Send a queued job's message; a lost one stays queued on its row (worker start
        resends every queued job)."""
        try:
            self.actor.send(job_id)
        except Exception:  # Redis unreachable: the job stays queued on its row
            log.exception("could not send job %s to the broker", job_id)

    def announce(self, job_id: int) -> None:
        """Send a just committed job's message (the dispatcher). When the broker is down the
        row is failed with :data:`UNSENT`, never left queued with no message, and the
        submitter gets a 503; its key queues the job again once the broker is back."""
        try:
            self.actor.send(job_id)
        except Exception as exc:  # Redis unreachable (redis.RedisError, or a closed pool)
            log.warning("could not send job %s to the broker (%s); marked failed", job_id, exc)
            with transaction(self.factory) as session:
                unsent = states.refuse_unsent(session, job_id, UNSENT)
            refused = f"job {job_id} was not queued" + (" and is marked failed" if unsent else "")
            raise broker_down(refused) from exc


def make_broker(settings: Settings, timing: JobTiming) -> RedisBroker:
    """A RedisBroker in ``<broker_prefix>-jobs`` with heartbeats and retries set from settings."""
    if settings.broker_url is None:
        raise ValueError("scale-out jobs need FORCESKILL_BROKER_URL")
    return RedisBroker(
        # the shared client's bounded timeouts: an unreachable Redis is an outage, not a hang
        client=redis_client(settings.broker_url, name="forceskill-jobs"),
        namespace=f"{settings.broker_prefix}-jobs",
        heartbeat_timeout=int(timing.stale_after_s * 1000),
        maintenance_chance=MAINTENANCE_CHANCE,
        middleware=[
            AgeLimit(),
            TimeLimit(time_limit=TIME_LIMIT_MS),
            ShutdownNotifications(),
            Retries(max_retries=MAX_MESSAGE_RETRIES),
        ],
    )


def _delay_ms(seconds: float) -> int:
    return max(int(seconds * 1000), 100)


def _take(factory: sessionmaker[Session], job_id: int, worker: str, timing: JobTiming) -> bool:
    """Claim the job for `worker`: False if there is nothing (left) to do; Retry if it is not
    ready yet or another worker still beats for it."""
    now = utcnow()
    with read_transaction(factory) as session:
        job = session.get(Job, job_id)
        if job is None or job.state in (JobState.SUCCEEDED, JobState.FAILED):
            return False
        state, run_after, heartbeat_at = job.state, job.run_after, job.heartbeat_at
    if state is JobState.RUNNING:
        if heartbeat_at is not None and heartbeat_at >= timing.stale_before(now):
            raise dramatiq.Retry("running on another worker", delay=_delay_ms(timing.stale_after_s))
        with transaction(factory) as session:
            states.requeue_abandoned(session, [job_id], timing.stale_before(now))
    elif run_after is not None and run_after > now:
        raise dramatiq.Retry("backing off", delay=_delay_ms((run_after - now).total_seconds()))
    with transaction(factory) as session:
        if states.claim(session, job_id, worker, utcnow()):
            return True
    raise dramatiq.Retry("claimed elsewhere", delay=_delay_ms(timing.heartbeat_s))


def _job_function(factory: sessionmaker[Session], timing: JobTiming) -> Callable[[int], None]:
    def run_job(job_id: int) -> None:
        """Run job `job_id` unless it is finished; a retryable failure is retried after the
        row's back-off (the Retries middleware redelivers it)."""
        worker = worker_name()
        if not _take(factory, job_id, worker, timing):
            return
        if run_claimed(factory, job_id, worker, timing) is JobState.QUEUED:
            with read_transaction(factory) as session:
                run_after = session.get_one(Job, job_id).run_after
            wait = (run_after - utcnow()).total_seconds() if run_after else timing.backoff_s
            raise dramatiq.Retry("retrying after a failure", delay=_delay_ms(wait))

    return run_job


def job_queue(settings: Settings, factory: sessionmaker[Session]) -> JobQueue:
    """The broker and the actor running this database's jobs with `factory`."""
    timing = JobTiming.from_settings(settings)
    broker = make_broker(settings, timing)
    actor: dramatiq.Actor[[int], None] = dramatiq.Actor(
        _job_function(factory, timing),
        broker=broker,
        actor_name=ACTOR,
        queue_name=QUEUE,
        priority=0,
        options={},
    )
    return JobQueue(broker=broker, actor=actor, timing=timing, factory=factory)


def resend_waiting(queue: JobQueue, factory: sessionmaker[Session]) -> int:
    """Send a message for every queued job (one lost to a broker outage at submit would wait
    forever); a duplicate is harmless, the row decides. Returns how many were sent."""
    requeue_abandoned_jobs(factory, queue.timing)
    with read_transaction(factory) as session:
        waiting = states.ready_ids(session, utcnow(), limit=10_000)
    for job_id in waiting:
        queue.send(job_id)
    return len(waiting)


def run_worker(queue: JobQueue, factory: sessionmaker[Session], threads: int) -> None:
    """Run a Dramatiq worker on `queue` until SIGINT or SIGTERM, then stop it gracefully."""
    stop = threading.Event()

    def request_stop(_signum: int, _frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    load_handlers()  # before consuming: the first job does not wait for the imports
    worker = dramatiq.Worker(queue.broker, queues={QUEUE}, worker_threads=threads)
    worker.start()
    resent = resend_waiting(queue, factory)
    log.info("job worker started with %d threads; %d waiting jobs sent", threads, resent)
    stop.wait()
    worker.stop()
    queue.broker.close()


def serve_jobs(settings: Settings, threads: int) -> None:
    """``forceskill worker``: run this site's jobs from the broker until stopped."""
    engine = make_engine(settings.database_url)
    factory = make_session_factory(engine)
    try:
        run_worker(job_queue(settings, factory), factory, threads)
    finally:
        engine.dispose()
