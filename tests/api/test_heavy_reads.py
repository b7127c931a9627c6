"""Issue 21 row 9: heavy reads do not crowd out light ones. At most `heavy_reads` compute at
once and `heavy_read_queue` more wait; a further one is refused with 503, ``Retry-After`` and
the error body while light requests are served; the one that waited is then computed in a
worker process and answers exactly as the request's own thread would, errors included; a
worker ends with its server, even a SIGKILLed one."""

from __future__ import annotations

import gc
import json
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from pydantic import BaseModel
from sqlalchemy import select
from tests import factories
from tests.conftest import _drop_postgres_database, new_migrated_database_url
from tests.databases import new_migrated_sqlite

from forceskill.api.app import create_app
from forceskill.api.heavy import HeavyReads
from forceskill.api.routers.figures import compute_cohort_figures
from forceskill.services.accounts import users
from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.assessment.fitting import fit_unfitted
from forceskill.services.assessment.proficiency_standard import StandardMethod
from forceskill.services.assessment.reference_cohort import import_reference
from forceskill.services.errors import InvalidInput
from forceskill.settings import Settings
from forceskill.storage.engine import (
    make_engine,
    make_session_factory,
    read_transaction,
    transaction,
)
from forceskill.storage.models import CohortInstructor, User, UserRole

SECRET = "heavy-reads-test-" + "s" * 32
FIGURES = "/api/v1/figures/cohort"


def _token(session: Any, user: User) -> str:
    principal = Principal(user=user, scopes=ROLE_SCOPES[user.role], via="session")
    return users.create_token(session, SECRET, principal, name="t", scopes=["read"]).token


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def site(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[tuple[FastAPI, dict]]:
    """A committed database (the reference cohort fitted, its instructor and a trainee) and
    an app on it allowing one heavy read at once and one waiting; the tokens by role."""
    url = new_migrated_database_url(request.param, tmp_path)
    engine = make_engine(url)
    with transaction(make_session_factory(engine)) as session:
        summary = import_reference(session, None, reference_force_n=10.0)
        fit_unfitted(session)
        instructor = factories.user(session, "instructor@test.local", UserRole.INSTRUCTOR)
        trainee = factories.user(session, "trainee@test.local", UserRole.TRAINEE)
        session.add(CohortInstructor(cohort_id=summary.cohort_id, user_id=instructor.id))
        tokens = {"instructor": _token(session, instructor), "trainee": _token(session, trainee)}
    engine.dispose()
    settings = Settings(database_url=url, secret_key=SECRET, heavy_reads=1, heavy_read_queue=1)
    app = create_app(settings)
    try:
        yield app, tokens
    finally:
        app.state.heavy_reads.close()
        app.state.engine.dispose()
        if request.param == "postgres":
            _drop_postgres_database(url)


def _client(app: FastAPI, token: str) -> TestClient:
    return TestClient(app, headers={"Authorization": f"Bearer {token}"})


@pytest.fixture
def earlier_children() -> set[int]:
    """Child processes running before the test's app exists (an earlier test's report workers
    still ending in this pytest process): none of them is the app's."""
    return {pid for pid in _children(os.getpid()) if _running(pid)}


def _apps_children(earlier: set[int]) -> list[int]:
    """The app's worker processes still running, as the kernel says (/proc): multiprocessing's
    own list can keep a worker that two threads joined at once (the pool's manager and close)."""
    return [
        pid
        for pid in _children(os.getpid())
        if _running(pid) and pid not in earlier and not _resource_tracker(pid)
    ]


def _resource_tracker(pid: int) -> bool:
    """multiprocessing's resource tracker, a child of every process that spawns (not a worker)."""
    try:
        return b"resource_tracker" in (Path("/proc") / str(pid) / "cmdline").read_bytes()
    except FileNotFoundError:
        return False


def test_beyond_the_limit_a_heavy_read_waits_or_is_refused_and_light_ones_are_served(
    earlier_children, site
):
    app, tokens = site
    answers: queue.Queue[httpx.Response] = queue.Queue()

    def ask() -> None:
        answers.put(_client(app, tokens["instructor"]).get(FIGURES))

    askers = [threading.Thread(target=ask) for _ in range(2)]
    with app.state.heavy_reads.slot():  # the one heavy read allowed, kept running
        for asker in askers:
            asker.start()
        refused = answers.get(timeout=120)  # the other waits for the slot
        assert refused.status_code == 503, refused.text[:300]
        assert refused.headers["Retry-After"] == "2"
        assert refused.json()["error"]["code"] == "heavy_reads_busy"
        assert refused.json()["error"]["details"] == {"retry_after_s": 2}
        me = _client(app, tokens["instructor"]).get("/api/v1/auth/me")
        assert me.status_code == 200 and me.json()["email"] == "instructor@test.local"
        assert answers.empty()
    served = answers.get(timeout=300)  # computed in a worker process once the slot is free
    for asker in askers:
        asker.join()
    assert served.status_code == 200, served.text[:300]
    assert served.json()["n_trials"] == 18
    assert _apps_children(earlier_children)  # the worker that computed it

    with read_transaction(app.state.session_factory) as session:
        user = session.scalars(select(User).where(User.email == "instructor@test.local")).one()
        principal = Principal(user=user, scopes=frozenset({"read"}), via="token")
        here = compute_cohort_figures(
            session,
            principal,
            cohort_id=None,
            date_from=None,
            date_to=None,
            exclude=None,
            standard_method=StandardMethod.of(app.state.settings),
        )
    assert served.json() == here.model_dump(mode="json")

    refused_role = _client(app, tokens["trainee"]).get(FIGURES)  # raised in the worker
    assert refused_role.status_code == 403
    assert refused_role.json()["error"] == {
        "code": "forbidden",
        "message": "only admin, instructor accounts may do this",
        "details": None,
    }
    app.state.heavy_reads.close()  # as when the server stops
    assert not _apps_children(earlier_children)


def _children(pid: int) -> set[int]:
    """The processes whose parent is `pid` (read from /proc)."""
    children = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except (FileNotFoundError, ProcessLookupError):
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
            children.add(int(entry.name))
    return children


def _running(pid: int) -> bool:
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _until(condition: Any, what: str) -> None:
    deadline = time.monotonic() + 120
    while not condition():
        assert time.monotonic() < deadline, what
        time.sleep(0.1)


def test_a_heavy_read_worker_ends_with_its_server_even_killed(tmp_path: Path):
    database = tmp_path / "server.db"
    new_migrated_sqlite(f"sqlite:///{database}")
    engine = make_engine(f"sqlite:///{database}")
    with transaction(make_session_factory(engine)) as session:
        token = _token(session, factories.user(session, "t@test.local", UserRole.TRAINEE))
    engine.dispose()
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    children: set[int] = set()
    server = subprocess.Popen(
        [sys.executable, "-m", "forceskill.cli", "serve", "--database", str(database),
         "--port", str(port)],
        env={**os.environ, "FORCESKILL_SECRET_KEY": SECRET},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        base = f"http://127.0.0.1:{port}"

        def up() -> bool:
            try:
                return httpx.get(f"{base}/api/v1/health", timeout=5).status_code == 200
            except httpx.TransportError:
                return False

        _until(up, "the server did not start")
        headers = {"Authorization": f"Bearer {token}"}
        refused = httpx.get(f"{base}{FIGURES}", headers=headers, timeout=300)
        assert refused.status_code == 403  # a trainee's, answered by a worker process
        children = _children(server.pid)
        assert children
    finally:
        server.send_signal(signal.SIGKILL)
        server.wait(60)
    try:
        _until(lambda: not any(_running(pid) for pid in children), "a worker outlived its server")
    finally:
        for pid in filter(_running, children):
            os.kill(pid, signal.SIGKILL)


class CollectorState(BaseModel):
    """Whether the cyclic garbage collector was on where a read computed."""

    enabled: bool


def collector_state(session: Any, principal: Principal) -> CollectorState:
    """A heavy read answering whether the collector is on while it computes."""
    return CollectorState(enabled=gc.isenabled())


def failing_read(session: Any, principal: Principal) -> CollectorState:
    """A heavy read that fails as a bad request would."""
    raise InvalidInput("this read fails")


def test_a_worker_computes_with_the_cycle_collector_off_and_turns_it_on_again(tmp_path: Path):
    url = f"sqlite:///{tmp_path / 'reads.db'}"
    new_migrated_sqlite(url)
    factory = make_session_factory(make_engine(url))
    reads = HeavyReads(limit=1, queue=0)  # one worker: every read below runs in the same one
    try:
        with transaction(factory) as session:
            factories.user(session, "i@test.local", UserRole.INSTRUCTOR)  # the worker reads it
        with read_transaction(factory) as session:
            user = session.scalars(select(User)).one()
            principal = Principal(user=user, scopes=ROLE_SCOPES[user.role], via="session")
            assert json.loads(reads.compute(factory, session, principal, collector_state)) == {
                "enabled": False
            }
            with pytest.raises(InvalidInput, match="this read fails"):
                reads.compute(factory, session, principal, failing_read)
        assert reads._workers(url).submit(gc.isenabled).result(timeout=120) is True
    finally:
        reads.close()
        factory.kw["bind"].dispose()
