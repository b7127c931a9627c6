"""Issue 10's ingest findings against a real app on a real SQLite file, through Starlette's
WebSocket test client: no server-side requests (3), bounded messages (4), revocation that reaches
open sockets (5), plausible calibrations and finite numbers (9), consistent bridge streams (13),
no token in a URL (17)."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
import serial
from fastapi.testclient import TestClient
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker
from starlette.websockets import WebSocketDisconnect
from tests import factories
from tests.databases import new_migrated_sqlite
from tests.event_loop import run_coroutine

from forceskill.api import sockets
from forceskill.api.app import create_app
from forceskill.instrument import ports as port_listing
from forceskill.instrument.reader import ScalpelReader
from forceskill.instrument.sample_block import block_from_rows, decode_block
from forceskill.services.ingest.bridge import binary_batch
from forceskill.settings import Settings
from forceskill.storage.models import Instrument, StreamChunk
from forceskill.storage.models_ingest import IngestGap, IngestStream

pytestmark = pytest.mark.timeout(120)

BRIDGE = "/api/v1/ingest/bridge"
SESSIONS = "/api/v1/ingest/sessions"
ORIGIN = {"origin": "http://testserver"}


@dataclass
class Site:
    client: TestClient
    db: sessionmaker[Session]
    world: factories.World
    trial_id: int


@pytest.fixture
def site(tmp_path: Path) -> Iterator[Site]:
    url = f"sqlite:///{tmp_path / 'site.db'}"
    new_migrated_sqlite(url)
    settings = Settings(database_url=url, secret_key="k" * 48, serial_ports="/dev/pts/*")
    app = create_app(settings)
    db = app.state.session_factory
    with db() as session:
        world = factories.build_world(session)
        trial = factories.recording_trial(session, world.subject.id)
        session.commit()
    with TestClient(app, raise_server_exceptions=False) as client:
        yield Site(client, db, world, trial.id)
    app.state.engine.dispose()


def login(site: Site, email: str) -> dict[str, str]:
    response = site.client.post(
        "/api/v1/auth/login", json={"email": email, "password": factories.PASSWORD}
    )
    assert response.status_code == 200, response.text
    return {"X-CSRF-Token": response.json()["csrf_token"]}


def new_token(site: Site, scopes: list[str]) -> tuple[int, str]:
    """(id, secret) of a trainee's token; leaves the client logged in as the trainee."""
    headers = login(site, site.world.trainee.email)
    response = site.client.post(
        "/api/v1/tokens", json={"name": "bridge", "scopes": scopes}, headers=headers
    )
    assert response.status_code == 201, response.text
    return response.json()["id"], response.json()["token"]


def rows(first: int, n: int) -> list[list[int]]:
    return [[k, k * 1000, 10_000_000, 5_000_000, 0] for k in range(first, first + n)]


def batch(site: Site, first: int, n: int, **extra: Any) -> dict[str, Any]:
    return {
        "type": "batch",
        "stream_id": "bridge-a",
        "trial_id": site.trial_id,
        "first_seq": first,
        "samples": rows(first, n),
        **extra,
    }


def refused(socket) -> tuple[dict, int, str]:  # type: ignore[no-untyped-def]
    """The error message, close code and close reason of a refused socket (after any live
    messages still on their way)."""
    error = socket.receive_json()
    while error["type"] != "error":
        error = socket.receive_json()
    with pytest.raises(WebSocketDisconnect) as closed:
        socket.receive_json()
    return error, closed.value.code, closed.value.reason


def acked(socket, message: dict[str, Any]) -> dict[str, Any]:  # type: ignore[no-untyped-def]
    socket.send_json(message)
    reply = socket.receive_json()
    assert reply["type"] == "ack", reply
    return reply


def chunks(site: Site) -> list[int]:
    with site.db() as session:
        return list(session.scalars(select(StreamChunk.first_seq).order_by(StreamChunk.first_seq)))


# -- finding 3: no server-side requests through the port ------------------------------------


@pytest.fixture
def opened(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Every attempt to open anything through pyserial or the reader, recorded."""
    calls: list[str] = []
    real_serial = serial.Serial

    def recording_serial(port: str, *args: Any, **kwargs: Any) -> serial.SerialBase:
        calls.append(port)
        return real_serial(port, *args, **kwargs)

    def recording_url(url: str, *args: Any, **kwargs: Any) -> serial.SerialBase:
        calls.append(url)
        raise AssertionError(f"serial_for_url({url!r}) must never be called")

    def recording_open(reader: ScalpelReader) -> serial.SerialBase:
        calls.append(reader.port)
        factory = reader._serial_factory or serial.Serial
        return factory(reader.port, baudrate=reader.baudrate, timeout=0.1)

    monkeypatch.setattr(serial, "Serial", recording_serial)
    monkeypatch.setattr(serial, "serial_for_url", recording_url)
    monkeypatch.setattr(ScalpelReader, "_open_port", recording_open)
    monkeypatch.setattr(port_listing.list_ports, "comports", lambda include_links=False: [])
    return calls


@pytest.mark.parametrize(
    "port",
    [
        "socket://127.0.0.1:9",
        "rfc2217://127.0.0.1:9",
        "loop://",
        "spy://loop://",
        "hwgrep://.*",
        "/etc/hostname",
        "/dev/ttyS77",
        "/dev/pts/../../etc/hostname",
    ],
)
def test_finding_3_ssrf_a_port_that_is_not_listed_is_refused_and_nothing_is_opened(
    site: Site, opened: list[str], port: str
) -> None:
    headers = login(site, site.world.trainee.email)
    listed = site.client.get("/api/v1/ingest/ports", headers=headers).json()
    assert port not in [p["device"] for p in listed]
    response = site.client.post(
        SESSIONS, json={"trial_id": site.trial_id, "port": port}, headers=headers
    )
    assert response.status_code == 422, response.text
    assert "not a serial port of the server" in response.json()["error"]["message"]
    assert opened == []
    assert site.client.get(SESSIONS, headers=headers).json() == []


def test_finding_3_a_port_the_operator_allows_is_listed_and_opened_as_a_device(
    site: Site, opened: list[str]
) -> None:
    master, slave = os.openpty()
    port = os.ttyname(slave)
    try:
        headers = login(site, site.world.trainee.email)
        listed = site.client.get("/api/v1/ingest/ports", headers=headers).json()
        assert port in [p["device"] for p in listed]
        response = site.client.post(
            SESSIONS, json={"trial_id": site.trial_id, "port": port}, headers=headers
        )
        assert response.status_code == 201, response.text
        body = response.json()
        assert body["port"] == port and body["calibration"]["nominal"]
        assert body["instrument"] is None  # a silent device names no instrument
        site.client.post(f"{SESSIONS}/{body['id']}/stop", headers=headers)
    finally:
        os.close(master)
        os.close(slave)
    assert opened and set(opened) == {port}


def comport(device: str, vid: int | None, description: str) -> SimpleNamespace:
    """An entry as pyserial's ``comports()`` gives it (a built-in UART has no USB vendor id)."""
    return SimpleNamespace(
        device=device, description=description, hwid="hwid", vid=vid, pid=None if vid is None
        else 0x6001, serial_number=None, manufacturer=None, product=None,
    )  # fmt: skip


def test_issue_21_row_8_a_built_in_uart_is_neither_listed_nor_opened_unless_configured(
    site: Site, opened: list[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    machine = [comport("/dev/ttyS0", None, "ttyS0"), comport("/dev/ttyUSB0", 0x0403, "FT232R")]
    monkeypatch.setattr(port_listing.list_ports, "comports", lambda include_links=False: machine)
    headers = login(site, site.world.trainee.email)
    listed = [p["device"] for p in site.client.get("/api/v1/ingest/ports", headers=headers).json()]
    assert "/dev/ttyUSB0" in listed and "/dev/ttyS0" not in listed
    response = site.client.post(
        SESSIONS, json={"trial_id": site.trial_id, "port": "/dev/ttyS0"}, headers=headers
    )
    assert response.status_code == 422, response.text
    assert "not a serial port of the server" in response.json()["error"]["message"]
    assert opened == []
    assert site.client.get(SESSIONS, headers=headers).json() == []


# -- findings 5 and 17: credentials, revocation ---------------------------------------------


def test_finding_17_a_token_in_the_url_is_refused_on_both_sockets(site: Site) -> None:
    _, token = new_token(site, ["ingest", "read"])
    site.client.cookies.clear()
    for path in (f"{BRIDGE}?token={token}", f"/api/v1/live/trials/{site.trial_id}?token={token}"):
        with site.client.websocket_connect(path) as socket:
            error, code, _ = refused(socket)
        assert code == 4401 and error["code"] == "not_authenticated"
    assert chunks(site) == []


def test_finding_5_revoking_a_token_closes_the_bridge_and_stores_nothing_after(site: Site) -> None:
    token_id, token = new_token(site, ["ingest"])
    headers = login(site, site.world.trainee.email)
    bearer = {"Authorization": f"Bearer {token}"}
    with site.client.websocket_connect(BRIDGE, headers=bearer) as socket:
        acked(socket, batch(site, 0, 20))
        revoked = site.client.delete(f"/api/v1/tokens/{token_id}", headers=headers)
        assert revoked.status_code == 200, revoked.text
        socket.send_json(batch(site, 20, 20))
        error, code, reason = refused(socket)
    assert (code, reason, error["message"]) == (4401, "token revoked", "token revoked")
    assert chunks(site) == [0]


def test_finding_5_an_idle_bridge_is_closed_when_its_token_is_revoked(site: Site) -> None:
    token_id, token = new_token(site, ["ingest"])
    headers = login(site, site.world.trainee.email)
    with site.client.websocket_connect(BRIDGE, headers={"Authorization": f"Bearer {token}"}) as s:
        acked(s, batch(site, 0, 20))
        site.client.delete(f"/api/v1/tokens/{token_id}", headers=headers)
        error, code, reason = refused(s)  # nothing sent: the socket's own re-check closes it
    assert (code, reason) == (4401, "token revoked") and error["type"] == "error"


def test_finding_5_logout_closes_the_browsers_live_socket(site: Site) -> None:
    headers = login(site, site.world.trainee.email)
    with site.client.websocket_connect(
        f"/api/v1/live/trials/{site.trial_id}", headers=ORIGIN
    ) as socket:
        assert socket.receive_json()["type"] == "hello"
        assert site.client.post("/api/v1/auth/logout", headers=headers).status_code == 204
        error, code, reason = refused(socket)
    assert (code, reason, error["message"]) == (4401, "session ended", "session ended")


def test_finding_5_deactivating_the_account_closes_its_sockets(site: Site) -> None:
    _, token = new_token(site, ["ingest"])  # leaves the trainee logged in: the browser's cookie
    bearer = {"Authorization": f"Bearer {token}"}
    live_path = f"/api/v1/live/trials/{site.trial_id}"
    with (
        site.client.websocket_connect(BRIDGE, headers=bearer) as bridge,
        site.client.websocket_connect(live_path, headers=ORIGIN) as live,
    ):
        acked(bridge, batch(site, 0, 20))
        assert live.receive_json()["type"] == "hello"
        admin = login(site, site.world.admin.email)
        response = site.client.patch(
            f"/api/v1/users/{site.world.trainee.id}", json={"is_active": False}, headers=admin
        )
        assert response.status_code == 200, response.text
        closed = [refused(bridge), refused(live)]
    for error, code, reason in closed:
        assert (code, reason) == (4401, "account deactivated")
        assert error["message"] == "account deactivated"


def test_finding_5_a_password_change_closes_the_sockets_of_the_old_credentials(
    site: Site,
) -> None:
    _, token = new_token(site, ["ingest"])  # leaves the trainee logged in: the browser's cookie
    bearer = {"Authorization": f"Bearer {token}"}
    live_path = f"/api/v1/live/trials/{site.trial_id}"
    with (
        site.client.websocket_connect(BRIDGE, headers=bearer) as bridge,
        site.client.websocket_connect(live_path, headers=ORIGIN) as live,
    ):
        acked(bridge, batch(site, 0, 20))
        assert live.receive_json()["type"] == "hello"
        admin = login(site, site.world.admin.email)
        response = site.client.patch(
            f"/api/v1/users/{site.world.trainee.id}",
            json={"password": "a much longer passphrase for 2026"},
            headers=admin,
        )
        assert response.status_code == 200, response.text
        (_, bridge_code, bridge_reason), (_, live_code, live_reason) = (
            refused(bridge),
            refused(live),
        )
    assert (bridge_code, bridge_reason) == (4401, "token revoked")
    assert (live_code, live_reason) == (4401, "session ended")
    assert chunks(site) == [0]


def test_finding_5_a_cookie_from_another_origin_is_refused(site: Site) -> None:
    login(site, site.world.trainee.email)
    path = f"/api/v1/live/trials/{site.trial_id}"
    for headers in ({"origin": "http://evil.example"}, {}):
        with site.client.websocket_connect(path, headers=headers) as socket:
            error, code, _ = refused(socket)
        assert code == 4401 and "same-origin" in error["message"]
    with site.client.websocket_connect(BRIDGE, headers=ORIGIN) as socket:  # cookies: no
        _, code, _ = refused(socket)
    assert code == 4401


# -- finding 4: bounded WebSocket messages --------------------------------------------------


def test_finding_4_websocket_messages_and_batches_are_bounded(site: Site) -> None:
    _, token = new_token(site, ["ingest"])
    bearer = {"Authorization": f"Bearer {token}"}
    with site.client.websocket_connect(BRIDGE, headers=bearer) as socket:
        socket.send_text(json.dumps(batch(site, 0, 1)) + " " * (1 << 20))
        error, code, _ = refused(socket)
    assert code == 4413 and error["code"] == "payload_too_large"
    with site.client.websocket_connect(BRIDGE, headers=bearer) as socket:
        socket.send_json(batch(site, 0, 10_001))
        error, code, _ = refused(socket)
    assert code == 4422 and "samples" in error["message"]
    assert chunks(site) == []


def binary(site: Site, first: int, n: int, **extra: Any) -> bytes:
    """The batch as the bridge sends it: a JSON header, then its samples as one block."""
    header = {k: v for k, v in batch(site, first, n, **extra).items() if k != "samples"}
    return binary_batch(header, block_from_rows(rows(first, n)))


def test_issue_28_a_binary_batch_is_stored_as_one_block_like_its_json_twin(site: Site) -> None:
    _, token = new_token(site, ["ingest"])
    with site.client.websocket_connect(BRIDGE, headers={"Authorization": f"Bearer {token}"}) as s:
        s.send_bytes(binary(site, 0, 20))
        assert s.receive_json() == {
            "type": "ack", "stream_id": "bridge-a", "first_seq": 0, "n_samples": 20,
            "duplicate": False,
        }  # fmt: skip
        s.send_bytes(binary(site, 0, 20))
        assert s.receive_json()["duplicate"]
        assert acked(s, batch(site, 0, 20))["duplicate"]  # the same samples sent as JSON
        s.send_bytes(binary(site, 20, 5))
        assert not s.receive_json()["duplicate"]
    with site.db() as session:
        stored = list(session.scalars(select(StreamChunk).order_by(StreamChunk.first_seq)))
    assert [(c.first_seq, c.last_seq, c.n_samples) for c in stored] == [(0, 19, 20), (20, 24, 5)]
    assert decode_block(stored[0].block).rows() == rows(0, 20)


def samples_in_header(message: bytes) -> bytes:
    """The message with a ``samples`` field added to its header (its length updated)."""
    length = int.from_bytes(message[:4], "little")
    header = json.loads(message[4 : 4 + length])
    text = json.dumps({**header, "samples": []}).encode()
    return len(text).to_bytes(4, "little") + text + message[4 + length :]


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda m: m[:3], "header's length"),
        (lambda m: (10**6).to_bytes(4, "little") + m[4:], "shorter than the header"),
        (lambda m: m[:-1], "bytes, not"),
        (lambda m: m.replace(b"FSB1", b"FSB2"), "FSB1"),
        (samples_in_header, "samples"),
    ],
    ids=["no-length", "short", "truncated-block", "magic", "samples-in-header"],
)
def test_issue_28_a_malformed_binary_batch_is_refused_and_nothing_is_stored(
    site: Site, damage: Any, message: str
) -> None:
    _, token = new_token(site, ["ingest"])
    with site.client.websocket_connect(BRIDGE, headers={"Authorization": f"Bearer {token}"}) as s:
        s.send_bytes(damage(binary(site, 0, 3)))
        error, code, _ = refused(s)
    assert code == 4422 and error["code"] == "invalid_input" and message in error["message"]
    assert chunks(site) == []


# -- finding 13: the bridge stream stays consistent -----------------------------------------


def test_finding_13_a_resend_with_other_content_is_a_conflict_and_changes_nothing(
    site: Site,
) -> None:
    _, token = new_token(site, ["ingest"])
    with site.client.websocket_connect(BRIDGE, headers={"Authorization": f"Bearer {token}"}) as s:
        acked(s, batch(site, 0, 20))
        assert acked(s, batch(site, 0, 20))["duplicate"]
        changed = batch(site, 0, 20)
        changed["samples"][5][2] += 1
        s.send_json(changed)
        error, code, _ = refused(s)
    assert code == 4409 and error["code"] == "conflict" and error["first_seq"] == 0
    with site.db() as session:
        (stored,) = session.scalars(select(StreamChunk))
        assert decode_block(stored.block).rows() == rows(0, 20)


def test_finding_13_repeating_a_stored_gap_is_idempotent(site: Site) -> None:
    _, token = new_token(site, ["ingest"])
    gap = {"first_missing": 20, "count": 5, "reason": "dropped"}
    with site.client.websocket_connect(BRIDGE, headers={"Authorization": f"Bearer {token}"}) as s:
        acked(s, batch(site, 0, 20))
        acked(s, batch(site, 25, 10, gaps=[gap]))
        acked(s, batch(site, 35, 10, gaps=[gap]))  # the bridge repeats it: no IntegrityError
        s.send_json(batch(site, 45, 10, gaps=[{**gap, "count": 6}]))  # overlaps stored samples
        error, code, _ = refused(s)
    assert code == 4409 and "overlaps" in error["message"]
    with site.db() as session:
        stream = session.scalar(select(IngestStream))
        assert stream.dropped_samples == 5 and stream.samples == 40
        assert session.scalar(select(func.count(IngestGap.id))) == 1


def test_finding_13_a_forward_jump_without_a_gap_is_recorded_as_an_unreported_gap(
    site: Site,
) -> None:
    _, token = new_token(site, ["ingest", "read"])
    bearer = {"Authorization": f"Bearer {token}"}
    with site.client.websocket_connect(BRIDGE, headers=bearer) as s:
        acked(s, batch(site, 0, 20))
        acked(s, batch(site, 30, 10))
    (status,) = site.client.get(SESSIONS, headers=bearer).json()
    assert status["gaps"] == [
        {"first_missing": 20, "count": 10, "reason": "unreported", "estimated": False}
    ]
    assert status["dropped_samples"] == 10
    assert [w["kind"] for w in status["warnings"]][-1] == "unreported_gap"


@pytest.mark.parametrize(
    "change",
    [
        {"first_seq": 2**63, "samples": [[2**63, 0, 1, 1, 0]]},
        {"first_seq": 2**31, "samples": [[2**31, 0, 1, 1, 0]]},
        {"samples": [[0, 2**64, 1, 1, 0]]},
        {"counters": {"crc_errors": 2**64}},
        {"gaps": [{"first_missing": 2**31 - 2, "count": 5, "reason": "dropped"}]},
        {"trial_id": 2**70},
    ],
    ids=["seq-2^63", "seq-2^31", "t_us-2^64", "counter-2^64", "gap-beyond", "trial-id"],
)
def test_finding_13_numbers_out_of_range_are_refused_with_a_message(
    site: Site, change: dict[str, Any]
) -> None:
    _, token = new_token(site, ["ingest"])
    with site.client.websocket_connect(BRIDGE, headers={"Authorization": f"Bearer {token}"}) as s:
        s.send_json({**batch(site, 0, 1), **change})
        error, code, _ = refused(s)
    assert code == 4422 and error["code"] == "invalid_input" and error["message"]
    assert chunks(site) == []


def test_finding_13_an_unexpected_failure_closes_the_socket_with_1011(
    site: Site, monkeypatch: pytest.MonkeyPatch
) -> None:
    from forceskill.services import ingest

    def broken(*args: Any, **kwargs: Any) -> None:
        raise RuntimeError("boom")

    monkeypatch.setattr(ingest, "accept_batch", broken)
    _, token = new_token(site, ["ingest"])
    with site.client.websocket_connect(BRIDGE, headers={"Authorization": f"Bearer {token}"}) as s:
        s.send_json(batch(site, 0, 1))
        with pytest.raises(WebSocketDisconnect) as closed:
            s.receive_json()
    assert closed.value.code == 1011


# -- finding 9: plausible calibrations, finite numbers --------------------------------------


@pytest.mark.parametrize("sensitivity", [1e-320, -3752.0, 0.0, 50.0, 1e9])
def test_finding_9_an_implausible_sensitivity_is_refused(site: Site, sensitivity: float) -> None:
    headers = login(site, site.world.instructor.email)
    with site.db() as session:
        instrument = Instrument(serial="SC-9", name="scalpel")
        session.add(instrument)
        session.commit()
    response = site.client.post(
        f"/api/v1/instruments/{instrument.id}/calibrations",
        json={"sensitivity_counts_per_n": sensitivity},
        headers=headers,
    )
    assert response.status_code == 422, response.text


class _Socket:
    def __init__(self) -> None:
        self.sent: list[str] = []

    async def send_text(self, text: str) -> None:
        self.sent.append(text)


def test_finding_9_a_message_with_a_non_finite_number_is_never_sent() -> None:
    socket = _Socket()

    async def send_all() -> list[bool]:
        return [
            await sockets.send(socket, {"type": "samples", "force_n": [1.0, math.inf]}),  # type: ignore[arg-type]
            await sockets.send(socket, {"type": "incision", "peak_n": math.nan}),  # type: ignore[arg-type]
            await sockets.send(socket, {"type": "samples", "force_n": [1.0]}),  # type: ignore[arg-type]
        ]

    assert run_coroutine(send_all()) == [False, False, True]
    assert [json.loads(t) for t in socket.sent] == [{"type": "samples", "force_n": [1.0]}]
