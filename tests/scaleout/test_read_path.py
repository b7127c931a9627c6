"""GETs only read (issue 13 item 1): on a real SQLite file, reads never wait for a writer, a read
transaction refuses to write, and a token's use is written apart, at most once a minute."""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select, text
from sqlalchemy.orm import Session, sessionmaker
from tests import factories
from tests.databases import new_migrated_sqlite
from tests.scaleout.uvicorn_thread import serve
from tests.services.jobs_support import finished, wait_for
from tests.synthetic_cohort import add_synthetic_cohort

from forceskill.api.app import create_app
from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.accounts.token_use import TokenUseRecorder
from forceskill.services.accounts.users import create_token
from forceskill.services.jobs import robot_jobs
from forceskill.services.jobs.principals import principal_params
from forceskill.services.robot import studies
from forceskill.settings import Settings
from forceskill.storage.engine import (
    ReadOnlyViolation,
    make_engine,
    make_session_factory,
    read_transaction,
    transaction,
)
from forceskill.storage.models import ApiToken, Cohort, UserRole

SECRET = "read-path-test-secret-" + "x" * 32
LOCK_WAIT_S = 30.0  # past any short write of the app; a lock held by this thread never frees


@dataclass(frozen=True)
class Site:
    """A migrated SQLite file with the test world, a small fitted cohort and admin tokens."""

    app: Any
    token: str
    write_token: str
    robot_token: str
    cohort_id: int
    trial_id: int


@pytest.fixture
def site(tmp_path: Path) -> Iterator[Site]:
    url = f"sqlite:///{tmp_path / 'site.db'}"
    new_migrated_sqlite(url)
    app = create_app(Settings(database_url=url, secret_key=SECRET))
    with transaction(app.state.session_factory) as session:
        world = factories.build_world(session)
        cohort = add_synthetic_cohort(session, 12, instructor_id=world.instructor.id)
        principal = Principal(world.admin, ROLE_SCOPES[UserRole.ADMIN], "session")
        token = create_token(session, SECRET, principal, name="reads", scopes=["read"]).token
        writes = create_token(session, SECRET, principal, name="writes", scopes=["write"]).token
        robot = create_token(session, SECRET, principal, name="robot", scopes=["robot"]).token
    yield Site(app, token, writes, robot, cohort.cohort_id, cohort.trial_ids[0])
    app.state.engine.dispose()


def reads(site: Site) -> list[str]:
    """GET paths covering health, lists, a stored fit, the trial, cohort and analytics reports."""
    return [
        "/api/v1/health",
        "/api/v1/auth/me",
        "/api/v1/trials?page_size=5",
        f"/api/v1/trials/{site.trial_id}/fit",
        f"/api/v1/figures/trials/{site.trial_id}",
        f"/api/v1/figures/cohort?cohort_id={site.cohort_id}",
        f"/api/v1/analytics/cohort?cohort_id={site.cohort_id}",
        "/api/v1/reference",
    ]


def test_reads_succeed_while_a_writer_holds_the_write_lock(site: Site) -> None:
    writer = site.app.state.engine.connect()
    held = writer.begin()  # BEGIN IMMEDIATE: the database's one write lock, held throughout
    writer.execute(text("INSERT INTO cohort (name, description, is_reference, created_at) "
                        "VALUES ('held by the writer', '', 0, CURRENT_TIMESTAMP)"))  # fmt: skip
    try:
        with serve(site.app) as base, httpx.Client(base_url=base, timeout=120) as client:
            client.headers["Authorization"] = f"Bearer {site.token}"
            answers = {path: client.get(path) for path in reads(site)}
            failed = {p: (r.status_code, r.text[:200]) for p, r in answers.items() if r.is_error}
            assert not failed, failed  # a read that waited for the lock would end 500 "locked"
            held.commit()
            write = client.post(
                "/api/v1/cohorts",
                json={"name": "after the writer"},
                headers={"Authorization": f"Bearer {site.write_token}"},
            )
            assert write.status_code == 201, write.text
    finally:
        if held.is_active:
            held.rollback()
        writer.close()
    with read_transaction(site.app.state.session_factory) as session:
        names = set(session.scalars(select(Cohort.name)))
    assert {"held by the writer", "after the writer"} <= names


def test_dmp_rollouts_compute_while_a_writer_holds_the_write_lock(site: Site) -> None:
    """DMP rollouts store nothing but their job's result: the job computes in a read
    transaction, so a held write lock neither delays nor fails the computation (in a write
    transaction it waited for it: past the client's 120 s)."""
    robot = {"Authorization": f"Bearer {site.robot_token}"}
    factory = site.app.state.session_factory
    with serve(site.app) as base, httpx.Client(base_url=base, timeout=120) as client:
        example = client.post("/api/v1/robot/demonstrations/example", headers=robot)
        assert example.status_code == 201, example.text
        demo_id = example.json()["id"]
    with read_transaction(factory) as session:
        robot = session.scalars(select(ApiToken).where(ApiToken.name == "robot")).one()
        principal = Principal(robot.user, frozenset(robot.scopes), "token")
        params = {"demonstration_id": demo_id, "principal": principal_params(principal),
                  "settings": {"kinds": ["regular"], "start": None, "goal": None, "tau": None,
                               "dt": None, "figures": False, "trajectories": False}}  # fmt: skip
    writer = site.app.state.engine.connect()
    held = writer.begin()  # BEGIN IMMEDIATE: the database's one write lock
    writer.execute(text("DELETE FROM cohort WHERE name = 'nobody'"))
    try:
        result = robot_jobs.dmp_rollouts(factory, params, lambda *_: None)
        assert [r["summary"]["kind"] for r in result["rollouts"]] == ["regular"]
    finally:
        held.rollback()
        writer.close()


def test_a_read_transaction_refuses_to_write_and_stores_nothing(
    session_factory: sessionmaker[Session],
) -> None:
    refused = pytest.raises(ReadOnlyViolation, match="Cohort")
    with refused, read_transaction(session_factory) as session:
        session.add(Cohort(name="never stored"))
        session.flush()
    with pytest.raises(ReadOnlyViolation), read_transaction(session_factory) as session:
        session.execute(Cohort.__table__.delete())
    with read_transaction(session_factory) as session:
        assert session.scalar(select(Cohort).where(Cohort.name == "never stored")) is None


def test_a_token_use_is_recorded_once_a_minute_after_the_request(site: Site) -> None:
    factory = site.app.state.session_factory

    def last_used() -> Any:
        with read_transaction(factory) as session:
            return session.scalar(select(ApiToken.last_used_at))

    assert last_used() is None
    with serve(site.app) as base, httpx.Client(base_url=base, timeout=120) as client:
        client.headers["Authorization"] = f"Bearer {site.token}"
        assert client.get("/api/v1/health").status_code == 200
        assert client.get("/api/v1/auth/me").status_code == 200
        first = None
        for _ in range(600):  # the write runs after the response: wait for it (60 s at most)
            if (first := last_used()) is not None:
                break
            time.sleep(0.1)
        assert first is not None
        for _ in range(5):
            assert client.get("/api/v1/auth/me").status_code == 200
    assert last_used() == first  # within the minute: recorded once


def test_recording_a_use_never_raises(tmp_path: Path) -> None:
    empty = make_engine(f"sqlite:///{tmp_path / 'no-tables.db'}")  # no api_token table at all
    recorder = TokenUseRecorder()
    assert recorder.due(7) and not recorder.due(7)
    recorder.record(make_session_factory(empty), 7)  # logs the failure, raises nothing
    empty.dispose()


def test_a_simulated_study_iteration_computes_without_holding_the_write_lock(
    site: Site, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A study run's phantom simulation and fit run in a read transaction: while they compute,
    another writer gets SQLite's write lock (inside the write transaction it never could: the
    job held the lock while it waited here, so it was 'database is locked' after the timeout);
    the run still stores each iteration. The timeout only lets the job's own short writes
    (heartbeat, progress, token use) finish; nothing here measures time."""
    database = site.app.state.engine.url.database
    evaluate = studies.simulated_evaluation
    lock_taken: list[bool] = []

    def evaluate_and_try_the_lock(*args: Any, **kwargs: Any) -> Any:
        other = sqlite3.connect(database, timeout=LOCK_WAIT_S)
        try:
            other.execute("BEGIN IMMEDIATE")
            other.rollback()
            lock_taken.append(True)
        except sqlite3.OperationalError:
            lock_taken.append(False)
        finally:
            other.close()
        return evaluate(*args, **kwargs)

    monkeypatch.setattr(studies, "simulated_evaluation", evaluate_and_try_the_lock)
    with TestClient(site.app) as client:
        client.headers["Authorization"] = f"Bearer {site.robot_token}"
        body = {"name": "sim", "mode": "simulated", "objective": "feature",
                "target": "smoothness", "phantom_seeds": 1, "max_iterations": 3}  # fmt: skip
        study = client.post("/api/v1/robot/studies", json=body)
        assert study.status_code == 201, study.text
        run = client.post(f"/api/v1/robot/studies/{study.json()['id']}/run", json={"iterations": 3})
        assert run.status_code == 202, run.text
        job = wait_for(site.app.state.session_factory, run.json()["id"], finished, "finished")
        assert job.state == "succeeded", job.error
        stored = client.get(f"/api/v1/robot/studies/{study.json()['id']}").json()
    assert lock_taken == [True, True, True]
    assert stored["iteration"] == 3
