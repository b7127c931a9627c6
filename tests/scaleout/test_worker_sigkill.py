"""A job survives SIGKILL of its worker: real `forceskill worker` processes on PostgreSQL and
Redis (a fresh database and a fresh key prefix), a real trial fit, exactly one fit row.

The test holds a row lock on the trial, so the first worker cannot store its fit before it is
killed: the kill lands mid-job whatever the machine's speed. The second worker is started (and
has swept the table) before the kill, so the job can only come back through Dramatiq's
redelivery of the dead worker's unacked message. Deadlines and polling only.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
import redis
from sqlalchemy import func, select, text
from sqlalchemy.orm import Session, sessionmaker
from tests.conftest import _drop_postgres_database, new_migrated_database_url

from forceskill.services.assessment.fitting import active_reference
from forceskill.services.assessment.reference_cohort import import_reference
from forceskill.services.jobs.dramatiq_queue import job_queue
from forceskill.services.jobs.fit_jobs import submit_trial_fit
from forceskill.services.jobs.submit import install_dispatcher
from forceskill.settings import Settings
from forceskill.storage.engine import make_engine, make_session_factory, transaction
from forceskill.storage.models import ModelFit, Trial
from forceskill.storage.models_jobs import Job, JobState

REDIS_URL = os.environ.get("FORCESKILL_TEST_REDIS_URL", "redis://127.0.0.1:6379/0")
HEARTBEAT_S = 0.5
DEADLINE_S = 180.0

pytestmark = [pytest.mark.postgres, pytest.mark.timeout(600)]


@pytest.fixture
def prefix() -> Iterator[str]:
    """A Redis key prefix of this test only; its keys are deleted afterwards."""
    client = redis.Redis.from_url(REDIS_URL)
    try:
        client.ping()
    except redis.RedisError:
        if os.environ.get("CI"):
            pytest.fail("Redis on 127.0.0.1:6379 is required in CI")
        pytest.skip("Redis on 127.0.0.1:6379 is not reachable")
    name = f"test-{uuid.uuid4().hex[:12]}"
    yield name
    for key in client.scan_iter(match=f"{name}*"):
        client.delete(key)
    client.close()


@pytest.fixture
def database_url(tmp_path: Path) -> Iterator[str]:
    url = new_migrated_database_url("postgres", tmp_path)
    yield url
    _drop_postgres_database(url)


def _worker(url: str, prefix: str, log: Path) -> subprocess.Popen[bytes]:
    env = os.environ | {
        "FORCESKILL_DATABASE_URL": url,
        "FORCESKILL_BROKER_URL": REDIS_URL,
        "FORCESKILL_BROKER_PREFIX": prefix,
        "FORCESKILL_JOB_HEARTBEAT_S": str(HEARTBEAT_S),
    }
    command = [sys.executable, "-m", "forceskill.cli", "worker", "--threads", "1"]
    return subprocess.Popen(command, env=env, stdout=log.open("ab"), stderr=subprocess.STDOUT)


def _wait_until_started(log: Path) -> str:
    """The worker's start-up line (logged once it consumes and has swept the table)."""
    deadline = time.monotonic() + DEADLINE_S
    while time.monotonic() < deadline:
        started = [line for line in log.read_text().splitlines() if "job worker started" in line]
        if started:
            return started[0]
        time.sleep(0.05)
    raise AssertionError(f"the worker never started:\n{log.read_text()}")


def _job(factory: sessionmaker[Session], job_id: int) -> Job:
    with transaction(factory) as session:
        return session.get_one(Job, job_id)


def _wait_for_state(factory: sessionmaker[Session], job_id: int, state: JobState, log: Path) -> Job:
    deadline = time.monotonic() + DEADLINE_S
    while time.monotonic() < deadline:
        if (job := _job(factory, job_id)).state is state:
            return job
        time.sleep(0.05)
    raise AssertionError(f"job never {state.value}: {_job(factory, job_id)}\n{log.read_text()}")


def test_a_sigkilled_workers_fit_is_redone_by_another_worker_once(database_url, prefix, tmp_path):
    settings = Settings(
        database_url=database_url,
        broker_url=REDIS_URL,
        broker_prefix=prefix,
        job_heartbeat_s=HEARTBEAT_S,
    )
    engine = make_engine(database_url)
    factory = make_session_factory(engine)
    queue = job_queue(settings, factory)
    install_dispatcher(factory, queue.send)  # what a server process does
    with transaction(factory) as session:
        import_reference(session, None, reference_force_n=10.0)
        active_reference(session)
        trial_id = session.scalars(select(Trial.id).where(Trial.label == "B")).one()
    first_log, second_log = tmp_path / "first.log", tmp_path / "second.log"
    first = second = None
    blocker = engine.connect()
    try:
        holding = blocker.begin()  # the first worker's store waits on this lock until it dies
        blocker.execute(text("SELECT id FROM trial WHERE id = :id FOR UPDATE"), {"id": trial_id})
        first = _worker(database_url, prefix, first_log)
        _wait_until_started(first_log)
        with transaction(factory) as session:
            job_id = submit_trial_fit(session, session.get_one(Trial, trial_id), None).id
        running = _wait_for_state(factory, job_id, JobState.RUNNING, first_log)
        assert f":{first.pid}:" in (running.worker or "")
        second = _worker(database_url, prefix, second_log)
        assert "0 waiting jobs sent" in _wait_until_started(second_log)
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=60)
        holding.rollback()
        assert _job(factory, job_id).state is JobState.RUNNING  # nothing was stored
        done = _wait_for_state(factory, job_id, JobState.SUCCEEDED, second_log)
    finally:
        blocker.close()
        for process in (first, second):
            if process is not None and process.poll() is None:
                process.send_signal(signal.SIGTERM)
                process.wait(timeout=60)
        queue.broker.close()
    assert f":{second.pid}:" in (done.worker or "")
    assert done.attempts == 2 and done.result_url == f"/api/v1/trials/{trial_id}/fit"
    with transaction(factory) as session:
        fits = session.scalar(select(func.count(ModelFit.id)).where(ModelFit.trial_id == trial_id))
    assert fits == 1
    engine.dispose()
