"""Jobs on real SQLite and PostgreSQL: idempotent submit, atomic claims, retries with back-off,
abandoned jobs queued again, and the embedded worker running what a commit announced."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from datetime import timedelta
from typing import Any

import pytest
from sqlalchemy import func, select, update
from sqlalchemy.orm import Session, sessionmaker
from tests.services.jobs_support import committed_database, finished, job_row, wait_for

from forceskill.services.errors import InvalidInput
from forceskill.services.jobs import job_handler, submit_job
from forceskill.services.jobs.embedded import (
    EmbeddedWorker,
    claim_next,
    requeue_abandoned_jobs,
    run_ready_jobs,
)
from forceskill.services.jobs.runner import job_result_url, run_claimed
from forceskill.services.jobs.states import JobTiming, succeed
from forceskill.services.jobs.submit import install_dispatcher
from forceskill.storage.base import utcnow
from forceskill.storage.engine import transaction
from forceskill.storage.models_jobs import Job, JobState

FAST = JobTiming(heartbeat_s=0.2, backoff_s=0.05)
FAILURES_LEFT: dict[str, int] = {}


@job_handler("test.echo")
def _echo(_factory: Any, params: dict[str, Any], progress: Any) -> dict[str, Any]:
    progress(0.5, "half way")
    return {"echo": params["value"]}


@job_handler("test.flaky")
def _flaky(_factory: Any, params: dict[str, Any], _progress: Any) -> dict[str, Any]:
    """Fails with an unexpected error as many times as its params say, then succeeds."""
    name = params["name"]
    if FAILURES_LEFT.get(name, 0) > 0:
        FAILURES_LEFT[name] -= 1
        raise RuntimeError(f"transient failure of {name}")
    return {"name": name}


@job_handler("test.refused")
def _refused(_factory: Any, _params: dict[str, Any], _progress: Any) -> dict[str, Any]:
    raise InvalidInput("this input can never be processed")


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def factory(request: pytest.FixtureRequest, tmp_path) -> Iterator[sessionmaker[Session]]:  # type: ignore[no-untyped-def]
    yield from committed_database(request.param, tmp_path)


def _submit(factory: sessionmaker[Session], kind: str, key: str, **kwargs: Any) -> int:
    with transaction(factory) as session:
        return submit_job(session, kind=kind, key=key, principal=None, **kwargs).id


def _count(factory: sessionmaker[Session]) -> int:
    with transaction(factory) as session:
        return session.scalar(select(func.count(Job.id))) or 0


def test_a_second_submit_of_a_key_returns_the_same_job(factory):
    first = _submit(factory, "test.echo", "echo:1", params={"value": 1})
    again = _submit(factory, "test.echo", "echo:1", params={"value": 2})
    other = _submit(factory, "test.echo", "echo:2", params={"value": 2})
    assert again == first != other
    assert _count(factory) == 2
    assert job_row(factory, first).params == {"value": 1}


def test_concurrent_submits_of_one_key_make_one_job(factory):
    ids: list[int] = []
    barrier = threading.Barrier(4)

    def submit() -> None:
        barrier.wait()
        ids.append(_submit(factory, "test.echo", "echo:race", params={"value": 0}))

    threads = [threading.Thread(target=submit) for _ in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert len(ids) == 4 and len(set(ids)) == 1
    assert _count(factory) == 1


def test_a_job_is_announced_only_after_its_transaction_commits(factory):
    announced: list[int] = []
    install_dispatcher(factory, announced.append)
    with pytest.raises(RuntimeError), transaction(factory) as session:
        submit_job(session, kind="test.echo", key="echo:r", params={"value": 0}, principal=None)
        raise RuntimeError("the request failed")
    assert announced == [] and _count(factory) == 0
    with transaction(factory) as session:
        job = submit_job(session, kind="test.echo", key="echo:c", params={}, principal=None)
        assert announced == []
    assert announced == [job.id]


def test_a_claim_is_taken_by_exactly_one_of_racing_workers(factory):
    submitted = {_submit(factory, "test.echo", f"echo:{n}", params={"value": n}) for n in range(12)}
    claimed: list[int] = []
    barrier = threading.Barrier(4)

    def work(name: str) -> None:
        barrier.wait()
        while (job_id := claim_next(factory, name)) is not None:
            claimed.append(job_id)

    threads = [threading.Thread(target=work, args=(f"w{n}",)) for n in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert sorted(claimed) == sorted(submitted)
    assert all(job_row(factory, j).attempts == 1 for j in submitted)


def test_a_run_records_progress_result_and_link(factory):
    job_id = _submit(factory, "test.echo", "echo:run", params={"value": 7})
    assert run_ready_jobs(factory, FAST) == 1
    job = job_row(factory, job_id)
    assert job.state is JobState.SUCCEEDED and job.progress == 1.0
    assert job.result == {"echo": 7} and job.result_url == job_result_url(job_id)
    assert job.attempts == 1 and job.finished_at is not None and job.error is None


def test_a_transient_failure_is_retried_after_a_back_off(factory):
    FAILURES_LEFT["twice"] = 2
    job_id = _submit(factory, "test.flaky", "flaky:twice", params={"name": "twice"})
    run_ready_jobs(factory, FAST)
    job = job_row(factory, job_id)
    assert job.state is JobState.QUEUED and job.attempts == 1
    assert "transient failure" in (job.error or "") and job.run_after is not None
    while not finished(job := job_row(factory, job_id)):
        run_ready_jobs(factory, FAST)
    assert job.state is JobState.SUCCEEDED and job.attempts == 3 and job.error is None


def test_attempts_are_bounded_and_a_failed_job_is_retried_only_on_request(factory):
    FAILURES_LEFT["always"] = 10**6
    params = {"name": "always"}
    job_id = _submit(factory, "test.flaky", "flaky:always", params=params, max_attempts=2)
    while not finished(job := job_row(factory, job_id)):
        run_ready_jobs(factory, FAST)
    assert job.state is JobState.FAILED and job.attempts == 2 and "transient" in (job.error or "")
    assert _submit(factory, "test.flaky", "flaky:always", params={"name": "always"}) == job_id
    assert job_row(factory, job_id).state is JobState.FAILED
    FAILURES_LEFT["always"] = 0
    _submit(factory, "test.flaky", "flaky:always", params={"name": "always"}, retry=True)
    again = job_row(factory, job_id)
    assert again.state is JobState.QUEUED and again.attempts == 0 and again.error is None
    run_ready_jobs(factory, FAST)
    assert job_row(factory, job_id).state is JobState.SUCCEEDED


def test_a_refused_input_fails_at_once_without_retries(factory):
    job_id = _submit(factory, "test.refused", "refused:1", params={})
    run_ready_jobs(factory, FAST)
    job = job_row(factory, job_id)
    assert job.state is JobState.FAILED and job.attempts == 1
    assert job.error == "this input can never be processed"


def test_an_abandoned_job_is_queued_again_and_its_old_worker_cannot_finish_it(factory):
    job_id = _submit(factory, "test.echo", "echo:abandoned", params={"value": 3})
    assert claim_next(factory, "dead-worker") == job_id
    assert requeue_abandoned_jobs(factory, FAST) == 0  # its heartbeat is fresh
    with transaction(factory) as session:
        old = utcnow() - timedelta(seconds=10 * FAST.stale_after_s)
        session.execute(update(Job).where(Job.id == job_id).values(heartbeat_at=old))
    assert requeue_abandoned_jobs(factory, FAST) == 1
    assert claim_next(factory, "successor") == job_id
    with transaction(factory) as session:
        assert not succeed(session, job_id, "dead-worker", {"late": True}, "/nowhere")
    assert run_claimed(factory, job_id, "successor", FAST) is JobState.SUCCEEDED
    job = job_row(factory, job_id)
    assert job.result == {"echo": 3} and job.attempts == 2


def test_the_embedded_worker_runs_what_a_commit_announced(factory):
    worker = EmbeddedWorker(factory, JobTiming(heartbeat_s=30.0, backoff_s=0.05))
    install_dispatcher(factory, worker.wake)
    worker.start()
    try:
        job_id = _submit(factory, "test.echo", "echo:embedded", params={"value": 5})
        job = wait_for(factory, job_id, finished, "finished")  # woken, not the 30 s poll
    finally:
        worker.stop(30.0)
    assert job.state is JobState.SUCCEEDED and job.result == {"echo": 5}


def test_the_embedded_worker_queues_again_what_a_dead_process_left_running(factory):
    job_id = _submit(factory, "test.echo", "echo:left", params={"value": 9})
    assert claim_next(factory, "killed-process") == job_id
    with transaction(factory) as session:
        old = utcnow() - timedelta(seconds=10 * FAST.stale_after_s)
        session.execute(update(Job).where(Job.id == job_id).values(heartbeat_at=old))
    worker = EmbeddedWorker(factory, FAST)
    worker.start()
    try:
        job = wait_for(factory, job_id, finished, "finished")
    finally:
        worker.stop(30.0)
    assert job.state is JobState.SUCCEEDED and job.attempts == 2
