"""Issue 21 row 2: an open socket loses its data as soon as its caller's access does.

Each test opens real sockets through the app on a real database file (and PostgreSQL), changes
who may see the trial (a demotion, a cohort's instructor removed, a subject unlinked from its
account, a subject or trial moved), committed by the admin's HTTP request or by another engine
(as another server process would), and checks that the live socket is closed with 4404 (as a
trial that does not exist) with no sample after the close, and that a bridge stores nothing more.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import delete, event, select, update
from sqlalchemy.orm import Session, sessionmaker
from starlette.websockets import WebSocketDisconnect
from tests import factories
from tests.conftest import _drop_postgres_database, new_migrated_database_url

from forceskill.api.app import create_app
from forceskill.settings import Settings
from forceskill.storage.engine import make_engine, make_session_factory, transaction
from forceskill.storage.models import CohortInstructor, StreamChunk, Subject, Trial

pytestmark = pytest.mark.timeout(120)

SECRET = "live-access-" + "k" * 40
BRIDGE = "/api/v1/ingest/bridge"
SAME_ORIGIN = {"Origin": "http://testserver"}


@dataclass
class Site:
    client: TestClient
    other_process: sessionmaker[Session]
    """Sessions on an engine of their own: commits the app sees only through the database."""
    world: factories.World
    trial_id: int

    @property
    def live_path(self) -> str:
        return f"/api/v1/live/trials/{self.trial_id}"


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def site(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Site]:
    url = new_migrated_database_url(request.param, tmp_path)
    engine = make_engine(url)
    app = create_app(Settings(database_url=url, secret_key=SECRET))
    try:
        with transaction(make_session_factory(engine)) as session:
            world = factories.build_world(session)
            trial_id = factories.recording_trial(session, world.subject.id).id
        with TestClient(app, raise_server_exceptions=False) as client:
            yield Site(client, make_session_factory(engine), world, trial_id)
    finally:
        app.state.engine.dispose()
        engine.dispose()
        if request.param == "postgres":
            _drop_postgres_database(url)


def login(site: Site, email: str) -> dict[str, str]:
    """Log the test client in as ``email`` (its cookie); the CSRF header to send."""
    response = site.client.post(
        "/api/v1/auth/login", json={"email": email, "password": factories.PASSWORD}
    )
    assert response.status_code == 200, response.text
    return {"X-CSRF-Token": response.json()["csrf_token"]}


def token(site: Site, email: str, scopes: list[str]) -> str:
    """A new API token of ``email``'s account (leaves the client logged in as them)."""
    headers = login(site, email)
    response = site.client.post(
        "/api/v1/tokens", json={"name": "t", "scopes": scopes}, headers=headers
    )
    assert response.status_code == 201, response.text
    return response.json()["token"]


def batch(site: Site, stream_id: str, first: int, n: int = 30) -> dict[str, Any]:
    """``n`` bridge samples from ``first`` (a light, steady press), as JSON."""
    samples = [[k, k * 33_333, 10_000_000 + 4_000, 5_000_000, 0] for k in range(first, first + n)]
    return {
        "stream_id": stream_id,
        "trial_id": site.trial_id,
        "first_seq": first,
        "samples": samples,
    }


def acked(bridge, message: dict[str, Any]) -> None:  # type: ignore[no-untyped-def]
    bridge.send_json(message)
    reply = bridge.receive_json()
    assert reply["type"] == "ack", reply


def first_samples(live) -> None:  # type: ignore[no-untyped-def]
    """Read the live socket until samples arrive: it is delivering data."""
    while live.receive_json()["type"] != "samples":
        pass


def closed(socket) -> tuple[dict[str, Any], int, str]:  # type: ignore[no-untyped-def]
    """Read up to the refusal; the error, close code and reason. Nothing follows the error but
    the close: a sample after it fails here."""
    message = socket.receive_json()
    while message["type"] != "error":
        message = socket.receive_json()
    with pytest.raises(WebSocketDisconnect) as disconnect:
        extra = socket.receive_json()
        pytest.fail(f"a message after the refusal: {extra}")
    return message, disconnect.value.code, disconnect.value.reason


def stored_batches(site: Site, stream_id: str) -> list[int]:
    with transaction(site.other_process) as session:
        query = select(StreamChunk.first_seq).where(StreamChunk.stream_id == stream_id)
        return sorted(session.scalars(query))


def watch_until_access_changes(site: Site, viewer: dict[str, str], change) -> None:  # type: ignore[no-untyped-def]
    """Open the live socket with ``viewer`` (cookie or bearer headers), feed it samples from
    the admin's bridge, ``change`` the viewer's access, keep feeding: the socket closes with
    4404 like a missing trial, and no sample arrives after."""
    admin_bridge = {"Authorization": f"Bearer {token(site, site.world.admin.email, ['ingest'])}"}
    if "Authorization" not in viewer:
        login(site, viewer["email"])  # the viewer's browser: its session cookie
    headers = {k: v for k, v in viewer.items() if k != "email"}
    with (
        site.client.websocket_connect(site.live_path, headers={**SAME_ORIGIN, **headers}) as live,
        site.client.websocket_connect(BRIDGE, headers=admin_bridge) as bridge,
    ):
        assert live.receive_json()["type"] == "hello"
        acked(bridge, batch(site, "admin-bridge", 0))
        first_samples(live)
        change()
        acked(bridge, batch(site, "admin-bridge", 30))  # the admin still records: data flows
        error, code, reason = closed(live)
    assert (code, reason) == (4404, "not_found")
    assert error["message"] == f"no trial with id {site.trial_id}"


def http_sees_trial(site: Site, bearer: str) -> int:
    """The status of ``GET /trials/{id}`` for a bearer token (the HTTP rule, for comparison)."""
    response = site.client.get(
        f"/api/v1/trials/{site.trial_id}", headers={"Authorization": f"Bearer {bearer}"}
    )
    return response.status_code


# -- the live socket -------------------------------------------------------------------------


def test_demoting_the_instructor_closes_their_live_socket(site: Site) -> None:
    read = token(site, site.world.instructor.email, ["read"])
    assert http_sees_trial(site, read) == 200

    def demote() -> None:
        admin = login(site, site.world.admin.email)
        response = site.client.patch(
            f"/api/v1/users/{site.world.instructor.id}", json={"role": "trainee"}, headers=admin
        )
        assert response.status_code == 200, response.text
        assert http_sees_trial(site, read) == 404

    watch_until_access_changes(site, {"email": site.world.instructor.email}, demote)


def test_removing_the_cohorts_instructor_closes_their_live_socket(site: Site) -> None:
    """Committed by another engine: the socket learns it from the database alone."""
    read = token(site, site.world.instructor.email, ["read"])

    def remove() -> None:
        with transaction(site.other_process) as session:
            session.execute(
                delete(CohortInstructor).where(
                    CohortInstructor.cohort_id == site.world.cohort.id,
                    CohortInstructor.user_id == site.world.instructor.id,
                )
            )
        assert http_sees_trial(site, read) == 404

    watch_until_access_changes(site, {"Authorization": f"Bearer {read}"}, remove)


def test_unlinking_the_subject_from_the_trainee_closes_their_live_socket(site: Site) -> None:
    read = token(site, site.world.trainee.email, ["read"])

    def unlink() -> None:
        admin = login(site, site.world.admin.email)
        response = site.client.patch(
            f"/api/v1/subjects/{site.world.subject.id}", json={"user_id": None}, headers=admin
        )
        assert response.status_code == 200, response.text
        assert http_sees_trial(site, read) == 404

    watch_until_access_changes(site, {"email": site.world.trainee.email}, unlink)


def test_moving_the_trial_to_another_subject_closes_the_live_socket(site: Site) -> None:
    """The trial now belongs to a subject of a cohort the instructor does not teach."""
    read = token(site, site.world.instructor.email, ["read"])

    def move() -> None:
        with transaction(site.other_process) as session:
            session.execute(
                update(Trial)
                .where(Trial.id == site.trial_id)
                .values(subject_id=site.world.other_subject.id)
            )
        assert http_sees_trial(site, read) == 404

    watch_until_access_changes(site, {"email": site.world.instructor.email}, move)


def test_moving_the_subject_to_another_cohort_closes_the_instructors_live_socket(
    site: Site,
) -> None:
    read = token(site, site.world.instructor.email, ["read"])

    def move() -> None:
        admin = login(site, site.world.admin.email)
        response = site.client.patch(
            f"/api/v1/subjects/{site.world.subject.id}",
            json={"cohort_id": site.world.other_cohort.id},
            headers=admin,
        )
        assert response.status_code == 200, response.text
        assert http_sees_trial(site, read) == 404

    watch_until_access_changes(site, {"Authorization": f"Bearer {read}"}, move)


# -- the bridge ------------------------------------------------------------------------------


def test_a_demoted_instructors_bridge_stores_nothing_more(site: Site) -> None:
    bearer = {"Authorization": f"Bearer {token(site, site.world.instructor.email, ['ingest'])}"}
    with site.client.websocket_connect(BRIDGE, headers=bearer) as bridge:
        acked(bridge, batch(site, "instructor-bridge", 0))
        admin = login(site, site.world.admin.email)
        response = site.client.patch(
            f"/api/v1/users/{site.world.instructor.id}", json={"role": "trainee"}, headers=admin
        )
        assert response.status_code == 200, response.text
        bridge.send_json(batch(site, "instructor-bridge", 30))
        assert bridge.receive_json()["type"] == "error"  # not an ack: not stored
        with pytest.raises(WebSocketDisconnect) as disconnect:
            bridge.receive_json()
    assert (disconnect.value.code, disconnect.value.reason) == (4404, "not_found")
    assert stored_batches(site, "instructor-bridge") == [0]


def test_an_idle_bridge_is_closed_when_its_subject_is_unlinked(site: Site) -> None:
    bearer = {"Authorization": f"Bearer {token(site, site.world.trainee.email, ['ingest'])}"}
    with site.client.websocket_connect(BRIDGE, headers=bearer) as bridge:
        acked(bridge, batch(site, "trainee-bridge", 0))
        with transaction(site.other_process) as session:
            session.get_one(Subject, site.world.subject.id).user_id = None
        error, code, reason = closed(bridge)  # nothing sent: the socket's own re-check
    assert (code, reason) == (4404, "not_found")
    assert error["message"] == f"no trial with id {site.trial_id}"
    assert stored_batches(site, "trainee-bridge") == [0]


# -- the re-check's cost ---------------------------------------------------------------------


def test_an_open_socket_rechecks_with_three_reads_and_no_write_lock(site: Site) -> None:
    """What an idle live socket runs on the app's database: only its re-checks (in the
    thread pool; a session cookie records no token use), each the same three SELECTs (the
    user, the session by its hash, the trial's visibility), in a read transaction: no
    ``BEGIN IMMEDIATE``, so twice a second per socket never queues behind SQLite's writers."""
    login(site, site.world.instructor.email)
    engine = site.client.app.state.engine
    statements: list[str] = []
    two_rechecks = threading.Event()

    def record(*args: object) -> None:  # (conn, cursor, statement, ...)
        if threading.current_thread().name.startswith("AnyIO worker"):
            statements.append(str(args[2]))
            if sum("FROM trial JOIN subject" in s for s in statements) >= 2:
                two_rechecks.set()

    with site.client.websocket_connect(site.live_path, headers=SAME_ORIGIN) as live:
        assert live.receive_json()["type"] == "hello"
        event.listen(engine, "before_cursor_execute", record)
        try:
            two_rechecks.wait()
        finally:
            event.remove(engine, "before_cursor_execute", record)
    assert "BEGIN IMMEDIATE" not in statements
    reads = {s for s in statements if s != "BEGIN"}
    assert len(reads) == 3 and all(s.startswith("SELECT") for s in reads), reads
