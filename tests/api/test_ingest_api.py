"""REST and bridge WebSocket of live ingest, on a real SQLite file (background threads write
to it, so the rolled-back test transaction of the shared fixtures cannot be used)."""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker
from starlette.websockets import WebSocketDisconnect
from tests import factories
from tests.databases import new_migrated_sqlite

from forceskill.api.app import create_app
from forceskill.settings import Settings
from forceskill.storage.models import StreamChunk, Trial
from forceskill.storage.models_ingest import IngestStream

pytestmark = pytest.mark.timeout(120)

BRIDGE = "/api/v1/ingest/bridge"


@dataclass
class Site:
    client: TestClient
    db: sessionmaker[Session]
    world: factories.World
    trial_id: int
    other_trial_id: int


def recording(session: Session, subject_id: int, label: str) -> Trial:
    return factories.recording_trial(session, subject_id, label)


@pytest.fixture
def overrides() -> dict[str, object]:
    """Settings of the site beyond its database and key (a test parametrizes it)."""
    return {}


@pytest.fixture
def site(tmp_path: Path, overrides: dict[str, object]) -> Iterator[Site]:
    url = f"sqlite:///{tmp_path / 'site.db'}"
    new_migrated_sqlite(url)
    app = create_app(Settings(database_url=url, secret_key="k" * 48, **overrides))
    db = app.state.session_factory
    with db() as session:
        world = factories.build_world(session)
        trial = recording(session, world.subject.id, "S01-live")
        other = recording(session, world.other_subject.id, "S02-live")
        session.commit()
    with TestClient(app, raise_server_exceptions=False) as client:
        yield Site(client, db, world, trial.id, other.id)
    app.state.engine.dispose()


def login(site: Site, email: str) -> dict[str, str]:
    response = site.client.post(
        "/api/v1/auth/login", json={"email": email, "password": factories.PASSWORD}
    )
    assert response.status_code == 200, response.text
    return {"X-CSRF-Token": response.json()["csrf_token"]}


def token(site: Site, scopes: list[str]) -> str:
    headers = login(site, site.world.trainee.email)
    response = site.client.post(
        "/api/v1/tokens", json={"name": "bridge", "scopes": scopes}, headers=headers
    )
    assert response.status_code == 201, response.text
    site.client.cookies.clear()
    return response.json()["token"]


def rows(first: int, n: int) -> list[list[int]]:
    return [[k, k * 1000, 10_000_000, 5_000_000, 0] for k in range(first, first + n)]


def batch(site: Site, first: int, n: int, stream: str = "bridge-a", trial: int | None = None):
    return {
        "type": "batch",
        "stream_id": stream,
        "trial_id": trial or site.trial_id,
        "first_seq": first,
        "samples": rows(first, n),
    }


def refused(socket) -> tuple[dict, int]:  # type: ignore[no-untyped-def]
    """The error message and the close code of a refused socket."""
    error = socket.receive_json()
    with pytest.raises(WebSocketDisconnect) as closed:
        socket.receive_json()
    return error, closed.value.code


def wait_for(site: Site, session_id: int, headers: dict[str, str], condition) -> dict:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + 30
    while True:
        body = site.client.get(f"/api/v1/ingest/sessions/{session_id}", headers=headers).json()
        if condition(body):
            return body
        assert time.monotonic() < deadline, body
        time.sleep(0.1)


def test_ports_list_the_emulator_and_need_the_ingest_scope(site: Site) -> None:
    headers = login(site, site.world.trainee.email)
    ports = site.client.get("/api/v1/ingest/ports", headers=headers)
    assert ports.status_code == 200
    assert "emulator" in [p["device"] for p in ports.json()]
    read_only = token(site, ["read"])
    refused_ = site.client.get(
        "/api/v1/ingest/ports", headers={"Authorization": f"Bearer {read_only}"}
    )
    assert refused_.status_code == 403 and "ingest" in refused_.json()["error"]["message"]


def test_a_trainee_records_from_the_emulator_tares_and_stops(site: Site) -> None:
    headers = login(site, site.world.trainee.email)
    started = site.client.post(
        "/api/v1/ingest/sessions",
        json={"trial_id": site.trial_id, "port": "emulator"},
        headers=headers,
    )
    assert started.status_code == 201, started.text
    body = started.json()
    assert body["state"] == "running" and body["live"] and body["source"] == "serial"
    assert body["nominal_calibration"] and body["warnings"][0]["kind"] == "nominal_calibration"
    session_id = body["id"]
    body = wait_for(site, session_id, headers, lambda b: b["samples"] >= 30)
    assert body["rate_hz"] and 20 < body["rate_hz"] < 40  # the emulator streams at 30 Hz
    tared = site.client.post(f"/api/v1/ingest/sessions/{session_id}/tare", headers=headers)
    assert tared.status_code == 200
    again = site.client.post(
        "/api/v1/ingest/sessions",
        json={"trial_id": site.trial_id, "port": "emulator"},
        headers=headers,
    )
    assert again.status_code == 409  # one serial session per trial
    stopped = site.client.post(f"/api/v1/ingest/sessions/{session_id}/stop", headers=headers)
    assert stopped.status_code == 200
    assert stopped.json()["state"] == "stopped" and not stopped.json()["live"]
    listed = site.client.get(f"/api/v1/ingest/sessions?trial_id={site.trial_id}", headers=headers)
    assert [s["id"] for s in listed.json()] == [session_id]
    with site.db() as session:
        stored = session.scalar(select(func.sum(StreamChunk.n_samples)))
    assert stored == stopped.json()["samples"] >= 30


def live_forces(socket, until) -> list[float]:  # type: ignore[no-untyped-def]
    """Forces of the live socket's ``samples`` messages, read until ``until(forces)`` holds."""
    forces: list[float] = []
    while not until(forces):
        message = socket.receive_json()
        if message["type"] == "samples":
            forces += message["force_n"]
    return forces


def test_issue_22_the_emulator_cuts_once_tared_and_a_tare_mid_cut_is_refused(site: Site) -> None:
    headers = login(site, site.world.trainee.email)
    live = f"/api/v1/live/trials/{site.trial_id}"
    with site.client.websocket_connect(live, headers={"Origin": "http://testserver"}) as socket:
        assert socket.receive_json()["type"] == "hello"
        started = site.client.post(
            "/api/v1/ingest/sessions",
            json={"trial_id": site.trial_id, "port": "emulator"},
            headers=headers,
        )
        assert started.status_code == 201, started.text
        session_id = started.json()["id"]
        # 5 s of samples: the reference trial's first cut starts 2 s in, but the emulated
        # trainee waits for the tare
        waiting = live_forces(socket, lambda f: len(f) >= 150)
        assert max(abs(f) for f in waiting[30:]) < 0.3
        tare = f"/api/v1/ingest/sessions/{session_id}/tare"
        assert site.client.post(tare, headers=headers).status_code == 200
        live_forces(socket, lambda f: bool(f) and f[-1] > 2.0)  # now it cuts
        refused = site.client.post(tare, headers=headers)
    assert refused.status_code == 409, refused.text
    error = refused.json()["error"]
    assert error["code"] == "tare_refused" and "Nothing was changed" in error["message"]
    details = error["details"]  # a cut rising through 2 N: pressed, moving, or both
    assert details["reasons"] and set(details["reasons"]) <= {"pressed", "moving"}
    assert details["force_n"] > details["max_force_n"] or details["std_n"] > details["max_std_n"]
    with site.db() as session:
        stream = session.scalar(select(IngestStream).where(IngestStream.id == session_id))
        assert len(stream.settings["tare_seqs"]) == 1  # only the accepted one
    assert site.client.post(
        f"/api/v1/ingest/sessions/{session_id}/stop", headers=headers
    ).is_success


@pytest.mark.parametrize(
    ("port", "trial", "protocol", "status"),
    [
        ("/dev/no-such-scalpel", "own", "auto", 422),
        ("emulator", "other", "auto", 404),
        ("emulator", "complete", "auto", 409),
        ("emulator", "missing", "auto", 404),
        ("emulator", "own", "morse", 422),
    ],
)
def test_bad_starts_are_refused_and_create_nothing(
    site: Site, port: str, trial: str, protocol: str, status: int
) -> None:
    headers = login(site, site.world.trainee.email)
    trial_id = {
        "own": site.trial_id,
        "other": site.other_trial_id,
        "complete": site.world.trial.id,
        "missing": 999_999,
    }[trial]
    response = site.client.post(
        "/api/v1/ingest/sessions",
        json={"trial_id": trial_id, "port": port, "protocol": protocol},
        headers=headers,
    )
    assert response.status_code == status, response.text
    assert site.client.get("/api/v1/ingest/sessions", headers=headers).json() == []


def test_bridge_batches_are_acknowledged_once_stored_and_deduplicated(site: Site) -> None:
    bearer = {"Authorization": f"Bearer {token(site, ['ingest'])}"}
    sent = [(0, False), (100, False), (0, True), (100, True), (200, False)]
    with site.client.websocket_connect(BRIDGE, headers=bearer) as socket:
        for first, duplicate in sent:
            socket.send_json(batch(site, first, 100))
            ack = socket.receive_json()
            assert ack == {
                "type": "ack",
                "stream_id": "bridge-a",
                "first_seq": first,
                "n_samples": 100,
                "duplicate": duplicate,
            }
    with site.db() as session:
        firsts = list(
            session.scalars(select(StreamChunk.first_seq).order_by(StreamChunk.first_seq))
        )
    assert firsts == [0, 100, 200]


def test_a_bridge_session_has_a_status_and_can_be_stopped(site: Site) -> None:
    bearer = {"Authorization": f"Bearer {token(site, ['ingest', 'read'])}"}
    with site.client.websocket_connect(BRIDGE, headers=bearer) as socket:
        socket.send_json(
            {**batch(site, 0, 50), "device": {"port": "/dev/ttyACM0", "protocol": "framed"}}
        )
        assert socket.receive_json()["type"] == "ack"
        socket.send_json(
            {
                **batch(site, 60, 50),
                "gaps": [{"first_missing": 50, "count": 10, "reason": "dropped"}],
            }
        )
        assert socket.receive_json()["type"] == "ack"
        (listed,) = site.client.get("/api/v1/ingest/sessions", headers=bearer).json()
        # a batch is stored, acknowledged, then analysed by the registry's worker: the stream
        # is live once its pipeline is built, which may come after the ack (seen under load)
        status = wait_for(site, listed["id"], bearer, lambda body: body["live"])
        assert status["source"] == "bridge" and status["port"] == "/dev/ttyACM0"
        assert status["samples"] == 100 and status["last_seq"] == 109
        assert status["gaps"] == [
            {"first_missing": 50, "count": 10, "reason": "dropped", "estimated": False}
        ]
        assert status["dropped_samples"] == 10
        stop = site.client.post(f"/api/v1/ingest/sessions/{status['id']}/stop", headers=bearer)
        assert stop.json()["state"] == "stopped"
        socket.send_json(batch(site, 110, 50))
        error, code = refused(socket)
    assert code == 4409 and error["code"] == "conflict" and error["first_seq"] == 110


@pytest.mark.parametrize(
    ("credential", "payload", "code"),
    [
        (None, None, 4401),
        (["read"], None, 4403),
        (["ingest"], "other-trial", 4404),
        (["ingest"], "not-json", 4422),
        (["ingest"], "seq-mismatch", 4422),
    ],
)
def test_bridge_refusals_say_why_and_store_nothing(
    site: Site, credential: list[str] | None, payload: str | None, code: int
) -> None:
    headers = {"Authorization": f"Bearer {token(site, credential)}"} if credential else {}
    with site.client.websocket_connect(BRIDGE, headers=headers) as socket:
        if payload == "other-trial":
            socket.send_json(batch(site, 0, 10, trial=site.other_trial_id))
        elif payload == "not-json":
            socket.send_text("{not json")
        elif payload == "seq-mismatch":
            socket.send_json({**batch(site, 0, 10), "first_seq": 5})
        error, closed = refused(socket)
    assert closed == code and error["type"] == "error" and error["message"]
    with site.db() as session:
        assert session.scalar(select(func.count(StreamChunk.id))) == 0


# -- issue 21 row 8: emulated scalpels are bounded per user and per site ---------------------


def emulator_processes() -> list[int]:
    """Pids of the running ``scalpel-emu`` processes this test process started (from /proc)."""
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:  # ended meanwhile
            continue
        name, fields = text[text.index("(") + 1 : text.rindex(")")], text.rsplit(")", 1)[1].split()
        if name == "scalpel-emu" and int(fields[1]) == os.getpid() and fields[0] != "Z":
            pids.append(int(stat.parent.name))
    return pids


def start_emulator(site: Site, headers: dict[str, str], trial_id: int):  # type: ignore[no-untyped-def]
    return site.client.post(
        "/api/v1/ingest/sessions", json={"trial_id": trial_id, "port": "emulator"}, headers=headers
    )


def stop_and_wait(site: Site, session_id: int, headers: dict[str, str]) -> None:
    """Stop a session and wait until it has ended (its emulator process is gone)."""
    site.client.post(f"/api/v1/ingest/sessions/{session_id}/stop", headers=headers)
    wait_for(site, session_id, headers, lambda body: not body["live"])


def test_a_trainee_runs_one_emulator_at_a_time_and_a_refused_start_starts_nothing(
    site: Site,
) -> None:
    with site.db() as session:
        second = factories.recording_trial(session, site.world.subject.id, "S01-live-2", 3)
        session.commit()
    headers = login(site, site.world.trainee.email)
    first = start_emulator(site, headers, site.trial_id)
    assert first.status_code == 201, first.text
    running = emulator_processes()
    assert len(running) == 1
    refused_ = start_emulator(site, headers, second.id)
    assert refused_.status_code == 409, refused_.text
    error = refused_.json()["error"]
    assert error["code"] == "conflict" and "FORCESKILL_MAX_EMULATORS_PER_USER" in error["message"]
    assert f"session {first.json()['id']}" in error["message"]
    assert error["details"] == {
        "setting": "FORCESKILL_MAX_EMULATORS_PER_USER",
        "limit": 1,
        "running": [{"session_id": first.json()["id"], "trial_id": site.trial_id}],
    }
    assert emulator_processes() == running  # nothing was started
    listed = site.client.get("/api/v1/ingest/sessions", headers=headers).json()
    assert [s["id"] for s in listed] == [first.json()["id"]]
    stop_and_wait(site, first.json()["id"], headers)
    assert emulator_processes() == []
    again = start_emulator(site, headers, second.id)  # the stopped one freed its place
    assert again.status_code == 201, again.text
    stop_and_wait(site, again.json()["id"], headers)


@pytest.mark.parametrize("overrides", [{"max_emulators": 1}])
def test_the_site_runs_at_most_max_emulators_and_says_which_limit(site: Site) -> None:
    headers = login(site, site.world.trainee.email)
    first = start_emulator(site, headers, site.trial_id)
    assert first.status_code == 201, first.text
    running = emulator_processes()
    other = login(site, site.world.other_trainee.email)
    refused_ = start_emulator(site, other, site.other_trial_id)
    assert refused_.status_code == 429, refused_.text
    error = refused_.json()["error"]
    assert error["code"] == "too_many_requests" and "FORCESKILL_MAX_EMULATORS" in error["message"]
    assert error["details"] == {"setting": "FORCESKILL_MAX_EMULATORS", "limit": 1, "running": []}
    assert emulator_processes() == running
    assert site.client.get("/api/v1/ingest/sessions", headers=other).json() == []
