"""The bridge: batching and its bounded buffer; streaming an emulated scalpel to a real server
(uvicorn in a subprocess) that is killed with SIGKILL and restarted; a stalled live client."""

from __future__ import annotations

import base64
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker
from websockets.sync.client import connect

from forceskill.bridge import (
    Batch,
    BatchBuffer,
    BridgeClient,
    BridgeError,
    BridgeOptionsError,
    bridge_url,
)
from forceskill.instrument.emulator import EmulatorOptions, run_emulator
from forceskill.instrument.sample_block import decode_block
from forceskill.reference_data import data_dir
from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.accounts.users import create_token, revoke_token
from forceskill.storage.engine import make_engine, make_session_factory
from forceskill.storage.models import (
    ApiToken,
    Incision,
    StreamChunk,
    Trial,
    TrialStatus,
    User,
    UserRole,
)
from forceskill.storage.models_ingest import IngestStream
from tests import factories
from tests.databases import new_migrated_sqlite

SECRET = "bridge-test-secret-" + "x" * 32


# -- batching --------------------------------------------------------------------------------


def rows(first: int, n: int) -> list[list[int]]:
    return [[k, k, 1, 2, 0] for k in range(first, first + n)]


def test_batches_are_sealed_by_size_or_age_and_never_change() -> None:
    buffer = BatchBuffer(batch_samples=10, max_delay_s=0.05, max_buffered_samples=1000)
    assert buffer.add(rows(0, 25), [], now=0.0)
    assert [(b.first_seq, len(b.rows)) for b in buffer.unacked()] == [(0, 10), (10, 10)]
    assert not buffer.seal_due(now=0.01)
    assert buffer.seal_due(now=0.06)  # the open batch (20..24) is old enough
    assert [(b.first_seq, len(b.rows)) for b in buffer.unacked()][-1] == (20, 5)
    buffer.add(rows(25, 3), [{"first_missing": 28, "count": 2, "reason": "dropped"}], now=0.1)
    buffer.add(rows(30, 2), [], now=0.1)
    buffer.seal_due(now=1.0)
    last = buffer.unacked()[-1]
    assert last.first_seq == 25 and last.gaps[0]["first_missing"] == 28
    assert buffer.ack(10, duplicate=False).first_seq == 10
    assert buffer.ack(10, duplicate=False) is None  # acknowledged twice: nothing left to drop
    assert [b.first_seq for b in buffer.unacked()] == [0, 20, 25]
    assert buffer.stats.acked_samples == 10


def test_sealing_by_age_waits_for_the_previous_acknowledgement() -> None:
    buffer = BatchBuffer(
        batch_samples=10, max_delay_s=0.05, max_buffered_samples=1000, max_waiting=1
    )
    buffer.add(rows(0, 3), [], now=0.0)
    assert buffer.due_in(now=0.02) == pytest.approx(0.03)
    assert buffer.seal_due(now=0.06)  # nothing awaits an ack: sealed by age
    buffer.add(rows(3, 4), [], now=0.07)
    assert buffer.due_in(now=0.2) is None  # the batch at 0 is not acknowledged yet
    assert not buffer.seal_due(now=0.2)
    buffer.add(rows(7, 8), [], now=0.2)  # the open batch keeps filling, and seals by size
    assert [(b.first_seq, len(b.rows)) for b in buffer.unacked()] == [(0, 3), (3, 10)]
    buffer.ack(0, duplicate=False)
    buffer.ack(3, duplicate=False)
    assert buffer.seal_due(now=0.26)  # acknowledged and old enough: what gathered goes
    assert [(b.first_seq, len(b.rows)) for b in buffer.unacked()] == [(13, 2)]
    assert buffer.due_in(now=0.3) is None  # no open batch


def test_a_full_buffer_drops_the_oldest_batch_as_a_reported_gap() -> None:
    buffer = BatchBuffer(batch_samples=10, max_delay_s=1.0, max_buffered_samples=30)
    buffer.add(rows(0, 50), [], now=0.0)
    assert [b.first_seq for b in buffer.unacked()] == [20, 30, 40]
    assert buffer.stats.overflow_samples == 20
    buffer.add(rows(50, 10), [], now=0.0)
    reported = {
        b.first_seq: [(g["first_missing"], g["count"], g["reason"]) for g in b.gaps]
        for b in buffer.unacked()
    }
    # each loss travels with the next batch formed after it
    assert reported == {
        30: [],
        40: [(0, 10, "bridge_overflow")],
        50: [(10, 10, "bridge_overflow")],
    }


def test_bridge_options_are_checked() -> None:
    assert bridge_url("http://h:8000") == "ws://h:8000/api/v1/ingest/bridge"
    assert bridge_url("https://h/base/") == "wss://h/base/api/v1/ingest/bridge"
    with pytest.raises(BridgeOptionsError, match="--server"):
        bridge_url("h:8000")
    with pytest.raises(BridgeOptionsError):
        BatchBuffer(batch_samples=0, max_delay_s=0.1, max_buffered_samples=10)
    with pytest.raises(BridgeOptionsError, match="token"):
        BridgeClient(port="loop://", server="http://h", token="", trial_id=1)


# -- a real server ---------------------------------------------------------------------------


@dataclass
class Server:
    db_path: Path
    port: int
    process: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> None:
        env = {**os.environ, "FORCESKILL_SECRET_KEY": SECRET}
        log = (self.db_path.parent / "server.log").open("ab")
        self.process = subprocess.Popen(
            [sys.executable, "-m", "forceskill.cli", "serve", "--database", str(self.db_path),
             "--port", str(self.port)],
            env=env,
            stdout=log,
            stderr=log,
        )  # fmt: skip
        log.close()
        deadline = time.monotonic() + 120  # start-up imports take long on a loaded machine
        while True:
            try:
                with urllib.request.urlopen(f"{self.url}/api/v1/health", timeout=1):
                    return
            except OSError:
                if time.monotonic() > deadline or self.process.poll() is not None:
                    self.kill()
                    raise AssertionError("the server did not come up") from None
                time.sleep(0.1)

    def kill(self, sig: int = signal.SIGKILL) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(sig)
            self.process.wait(timeout=30)


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@dataclass
class Site:
    server: Server
    db: sessionmaker[Session]
    trial_id: int
    token: str


@pytest.fixture(scope="module")
def running(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Server, sessionmaker, str]]:
    """One server for the module (its start-up imports take seconds), its database and a
    trainee's token with the ingest and read scopes."""
    path = tmp_path_factory.mktemp("server") / "server.db"
    new_migrated_sqlite(f"sqlite:///{path}")
    engine = make_engine(f"sqlite:///{path}")
    db = make_session_factory(engine)
    with db() as session:
        world = factories.build_world(session)
        principal = Principal(world.trainee, ROLE_SCOPES[UserRole.TRAINEE], "session")
        token = create_token(session, SECRET, principal, name="b", scopes=["ingest", "read"])
        session.commit()
    server = Server(path, free_port())
    server.start()
    yield server, db, token.token
    server.kill()
    engine.dispose()


@pytest.fixture
def site(running: tuple[Server, sessionmaker, str]) -> Site:
    """A new recording trial of the trainee's subject on the running server."""
    server, db, token = running
    if server.process is None or server.process.poll() is not None:
        server.start()
    with db() as session:
        attempt = session.scalar(select(func.count(Trial.id))) + 10
        subject_id = session.scalar(select(Trial.subject_id).order_by(Trial.id))
        trial = factories.recording_trial(session, subject_id, f"S01-live-{attempt}", attempt)
        session.commit()
    return Site(server, db, trial.id, token)


def reference_replay(rate_hz: int, pause_s: float) -> EmulatorOptions:
    return EmulatorOptions(
        rate_hz=rate_hz,
        script=data_dir() / "forces.csv",
        trial="B",
        force_scale=4.0,
        script_rate_hz=rate_hz,
        pause_s=pause_s,
    )


def wait_until(condition: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def trial_status(site: Site) -> TrialStatus:
    with site.db() as session:
        return session.get(Trial, site.trial_id).status


@pytest.mark.timeout(240)
def test_a_bridged_emulator_trial_is_segmented_on_the_server(site: Site) -> None:
    with run_emulator(reference_replay(1000, 0.1)) as emulator:
        bridge = BridgeClient(
            port=emulator.path, server=site.server.url, token=site.token, trial_id=site.trial_id
        )
        runner = threading.Thread(target=bridge.run, daemon=True)
        runner.start()
        wait_until(lambda: trial_status(site) is not TrialStatus.RECORDING, 60, "completion")
        bridge.stop()
        runner.join(30)
    assert bridge.stats.unacked_at_exit == 0 and bridge.stats.connects == 1
    with site.db() as session:
        incisions = session.scalars(select(Incision).where(Incision.trial_id == site.trial_id))
        assert [i.index for i in incisions] == list(range(1, 13))
        stream = session.scalar(select(IngestStream).where(IngestStream.trial_id == site.trial_id))
        assert stream.source.value == "bridge" and stream.stream_id == bridge.stream_id
        assert stream.samples == bridge.stats.acked_samples


@pytest.mark.timeout(180)
def test_samples_acknowledged_before_a_sigkill_are_stored_exactly_once(site: Site) -> None:
    acked: list[tuple[float, Batch]] = []
    with run_emulator(EmulatorOptions(rate_hz=1000, incisions=50)) as emulator:
        bridge = BridgeClient(
            port=emulator.path,
            server=site.server.url,
            token=site.token,
            trial_id=site.trial_id,
            batch_samples=100,
            on_ack=lambda batch: acked.append((time.monotonic(), batch)),
        )
        runner = threading.Thread(target=bridge.run, daemon=True)
        runner.start()
        wait_until(lambda: len(acked) >= 20, 30, "acknowledgements")
        site.server.kill(signal.SIGKILL)
        killed_at = time.monotonic()
        before_kill = [b for t, b in acked if t <= killed_at]
        time.sleep(1.0)  # the bridge keeps reading and buffering while the server is gone
        site.server.start()
        wait_until(lambda: len(acked) >= len(before_kill) + 30, 60, "acks after the restart")
        bridge.stop()
        runner.join(60)
    stats = bridge.stats
    assert stats.connects >= 2 and stats.unacked_at_exit == 0 and stats.overflow_samples == 0
    with site.db() as session:
        mine = StreamChunk.stream_id == bridge.stream_id
        chunks = {
            c.first_seq: decode_block(c.block).seq.tolist()
            for c in session.scalars(select(StreamChunk).where(mine))
        }
        stream = session.scalar(
            select(IngestStream).where(IngestStream.stream_id == bridge.stream_id)
        )
        assert stream.samples == sum(len(v) for v in chunks.values())  # counters survived
        assert session.scalar(select(func.count(StreamChunk.id)).where(mine)) == len(chunks)
    for batch in before_kill:
        assert chunks[batch.first_seq] == [row[0] for row in batch.rows]
    seqs = [s for v in chunks.values() for s in v]
    assert len(seqs) == len(set(seqs))  # exactly once
    assert len(seqs) == stats.acked_samples - sum(len(b.rows) for _, b in acked if False)


def ws_handshake(port: int, path: str, token: str) -> socket.socket:
    """A raw WebSocket client that upgrades and then never reads (a stalled browser tab)."""
    raw = socket.create_connection(("127.0.0.1", port))
    raw.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    key = base64.b64encode(os.urandom(16)).decode()
    raw.sendall(
        (
            f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
            f"Authorization: Bearer {token}\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
        ).encode()
    )
    assert raw.recv(12).startswith(b"HTTP/1.1 101")
    return raw


@pytest.mark.timeout(240)
def test_a_client_that_stops_reading_slows_neither_ingest_nor_other_clients(site: Site) -> None:
    path = f"/api/v1/live/trials/{site.trial_id}"
    stalled = ws_handshake(site.server.port, path, site.token)
    messages: list[dict] = []
    bearer = {"Authorization": f"Bearer {site.token}"}

    def follow() -> None:
        with connect(f"ws://127.0.0.1:{site.server.port}{path}", additional_headers=bearer) as live:
            while not messages or messages[-1]["type"] != "trial_complete":
                messages.append(json.loads(live.recv(timeout=60)))

    follower = threading.Thread(target=follow, daemon=True)
    follower.start()
    with run_emulator(reference_replay(1000, 0.1)) as emulator:
        bridge = BridgeClient(
            port=emulator.path, server=site.server.url, token=site.token, trial_id=site.trial_id
        )
        runner = threading.Thread(target=bridge.run, daemon=True)
        runner.start()
        follower.join(60)
        bridge.stop()
        runner.join(30)
    stalled.close()
    assert messages and messages[-1]["type"] == "trial_complete"
    assert [m["index"] for m in messages if m["type"] == "incision"] == list(range(1, 13))
    assert bridge.stats.unacked_at_exit == 0
    assert trial_status(site) is not TrialStatus.RECORDING


@pytest.mark.timeout(240)
def test_finding_5_a_revoked_token_stops_the_bridge_and_nothing_is_stored_after(
    site: Site,
) -> None:
    with site.db() as session:
        trainee = session.scalar(select(User).where(User.email == "trainee@test.local"))
        principal = Principal(trainee, ROLE_SCOPES[UserRole.TRAINEE], "session")
        made = create_token(session, SECRET, principal, name="revoked", scopes=["ingest"])
        session.commit()
    acks: list[Batch] = []
    failures: list[BaseException] = []
    with run_emulator(EmulatorOptions(rate_hz=1000, incisions=50)) as emulator:
        bridge = BridgeClient(
            port=emulator.path,
            server=site.server.url,
            token=made.token,
            trial_id=site.trial_id,
            batch_samples=50,
            on_ack=acks.append,
        )

        def run() -> None:
            try:
                bridge.run()
            except BaseException as exc:
                failures.append(exc)

        runner = threading.Thread(target=run, daemon=True)
        runner.start()
        wait_until(lambda: len(acks) >= 5, 30, "acknowledgements")
        with site.db() as session:
            revoke_token(session, principal, made.row.id)
            session.commit()
        runner.join(30)  # the bridge stops by itself
    assert not runner.is_alive()
    (failure,) = failures
    assert isinstance(failure, BridgeError) and "token revoked" in str(failure)
    assert bridge.stats.connects == 1  # it did not reconnect and resend
    with site.db() as session:
        revoked_at = session.get(ApiToken, made.row.id).revoked_at
        mine = StreamChunk.stream_id == bridge.stream_id
        after = session.scalar(
            select(func.count(StreamChunk.id)).where(mine, StreamChunk.received_at > revoked_at)
        )
        assert after == 0
