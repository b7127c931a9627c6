"""A `forceskill serve` whose broker (Redis) is unreachable (issue 13): login answers 503 with
the error body and changes nothing (the shared limiter fails closed), a fit request answers 503
and its job row says failed instead of queued, every bridge batch is still stored and
acknowledged, health reports the broker. With a throwaway `redis-server` (when the binary
exists) Redis is stopped under a running server and started again: logins, job submission (same
job, same key) and live fan-out come back. Real PostgreSQL, real processes; deadlines and
polling only."""

from __future__ import annotations

import json
import shutil
import subprocess
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import redis
from sqlalchemy import func, select
from tests import factories
from tests.scaleout.servers import (
    SECRET,
    ServerProcess,
    bearer,
    broker_env,
    free_port,
    postgres_database,
    running,
    seed_site,
)
from websockets.sync.client import connect

from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.accounts.users import create_token
from forceskill.services.jobs.fit_jobs import TRIAL_FIT
from forceskill.storage.engine import make_engine, make_session_factory
from forceskill.storage.models import LoginSession, StreamChunk, Trial, User, UserRole
from forceskill.storage.models_jobs import Job, JobState

pytestmark = [pytest.mark.postgres, pytest.mark.timeout(600)]

PASSWORD_IN_URL = "s3cret-broker-pw"
REDIS_SERVER = shutil.which("redis-server")
PREFIX = "outage"


@dataclass(frozen=True)
class Fixture:
    """The seeded site, a trainee's read/write/ingest token and the trainee's complete trial."""

    database_url: str
    email: str
    token: str
    live_trial_id: int
    fit_trial_id: int


def _seed(database_url: str) -> Fixture:
    site = seed_site(database_url)
    engine = make_engine(database_url)
    try:
        with make_session_factory(engine)() as session:
            trainee = session.scalars(
                select(User).where(User.email == site.emails["trainee"])
            ).one()
            principal = Principal(trainee, ROLE_SCOPES[UserRole.TRAINEE], "session")
            token = create_token(
                session, SECRET, principal, name="outage", scopes=["read", "write", "ingest"]
            )
            fit_trial = session.scalars(select(Trial).where(Trial.label == "S01-1")).one()
            session.commit()
            return Fixture(database_url, trainee.email, token.token, site.trial_id, fit_trial.id)
    finally:
        engine.dispose()


def _rows(database_url: str) -> tuple[int, int, list[tuple[JobState, str | None]]]:
    """Login sessions, stored bridge samples, and each fit job's (state, error)."""
    engine = make_engine(database_url)
    try:
        with make_session_factory(engine)() as session:
            logins = session.scalar(select(func.count()).select_from(LoginSession)) or 0
            samples = session.scalar(select(func.coalesce(func.sum(StreamChunk.n_samples), 0)))
            jobs = session.execute(
                select(Job.state, Job.error).where(Job.kind == TRIAL_FIT).order_by(Job.id)
            )
            return logins, int(samples or 0), [(state, error) for state, error in jobs]
    finally:
        engine.dispose()


def _call(
    server: ServerProcess, method: str, path: str, body: object = None, token: str | None = None
) -> tuple[int, dict[str, Any]]:
    """One JSON request: its status and JSON body."""
    data = None if body is None else json.dumps(body).encode()
    headers = {"Content-Type": "application/json", **(bearer(token) if token else {})}
    request = urllib.request.Request(f"{server.url}{path}", data, headers, method=method)
    try:
        with urllib.request.urlopen(request, timeout=60) as answer:
            return answer.status, json.load(answer)
    except urllib.error.HTTPError as refused:
        return refused.code, json.load(refused)


def _login(server: ServerProcess, fixture: Fixture) -> tuple[int, dict[str, Any]]:
    body = {"email": fixture.email, "password": factories.PASSWORD}
    return _call(server, "POST", "/api/v1/auth/login", body)


def _fit(server: ServerProcess, fixture: Fixture) -> tuple[int, dict[str, Any]]:
    return _call(server, "POST", f"/api/v1/trials/{fixture.fit_trial_id}/fit", token=fixture.token)


def _broker_health(server: ServerProcess) -> str:
    status, body = _call(server, "GET", "/api/v1/health")
    assert status == 200 and body["status"] == "ok", body
    return body["broker"]


def _send_batches(server: ServerProcess, fixture: Fixture, first_seq: int, count: int) -> int:
    """``count`` one-sample bridge batches from ``first_seq``; returns the samples acknowledged."""
    acked = 0
    path = "/api/v1/ingest/bridge"
    with connect(server.ws(path), additional_headers=bearer(fixture.token)) as bridge:
        for seq in range(first_seq, first_seq + count):
            batch = {
                "stream_id": "outage",
                "trial_id": fixture.live_trial_id,
                "first_seq": seq,
                "samples": [[seq, seq * 33_333, 10_000_000, 5_000_000, 0]],
            }
            bridge.send(json.dumps(batch))
            ack = json.loads(bridge.recv(timeout=60))
            assert ack["type"] == "ack" and not ack["duplicate"], ack
            acked += ack["n_samples"]
    return acked


def _assert_broker_down(server: ServerProcess, fixture: Fixture, first_seq: int) -> None:
    """Everything the issue asks of a server whose broker does not answer."""
    logins, samples, jobs = _rows(fixture.database_url)
    assert _broker_health(server) == "unavailable"

    status, body = _login(server, fixture)
    assert status == 503, body
    assert body["error"]["code"] == "service_unavailable"
    assert "broker" in body["error"]["message"] and body["error"]["details"] == {
        "service": "broker"
    }
    assert PASSWORD_IN_URL not in json.dumps(body)

    status, body = _fit(server, fixture)
    assert status == 503, body
    assert (
        body["error"]["code"] == "service_unavailable" and "not queued" in body["error"]["message"]
    )

    acked = _send_batches(server, fixture, first_seq, 20)
    assert acked == 20
    after_logins, after_samples, after_jobs = _rows(fixture.database_url)
    assert after_logins == logins  # the refused login opened no session
    assert after_samples == samples + acked  # every acknowledged sample is stored
    assert len(after_jobs) == max(len(jobs), 1)  # one job per key, however often it is asked
    state, error = after_jobs[-1]
    assert state is JobState.FAILED and error is not None and "broker" in error


def test_a_dead_broker_refuses_logins_and_jobs_but_stores_every_batch(tmp_path: Path) -> None:
    with postgres_database() as url:
        fixture = _seed(url)
        dead = f"redis://:{PASSWORD_IN_URL}@127.0.0.1:{free_port()}/0"
        env = broker_env(PREFIX, url, FORCESKILL_BROKER_URL=dead)
        server = ServerProcess(tmp_path / "dead-broker.log", env)
        with running([server]):
            _assert_broker_down(server, fixture, first_seq=0)
            _assert_broker_down(server, fixture, first_seq=20)  # asked again: still one job
        assert PASSWORD_IN_URL not in (tmp_path / "dead-broker.log").read_text()


class ThrowawayRedis:
    """A `redis-server` of its own on one port, without persistence, stopped and started at will."""

    def __init__(self, log: Path) -> None:
        self.port = free_port()
        self.log = log
        self.process: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def start(self) -> None:
        """Start it and wait until it answers (60 s deadline)."""
        assert REDIS_SERVER is not None
        with self.log.open("ab") as out:
            self.process = subprocess.Popen(
                [REDIS_SERVER, "--port", str(self.port), "--bind", "127.0.0.1",
                 "--save", "", "--appendonly", "no"],
                stdout=out,
                stderr=subprocess.STDOUT,
            )  # fmt: skip
        client = redis.Redis.from_url(self.url, socket_timeout=2)
        deadline = time.monotonic() + 60
        while True:
            try:
                client.ping()
                break
            except redis.RedisError:
                assert self.process.poll() is None, f"redis-server exited; see {self.log}"
                assert time.monotonic() < deadline, "redis-server did not answer"
                time.sleep(0.1)
        client.close()

    def stop(self) -> None:
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            self.process.wait(timeout=30)


@contextmanager
def throwaway_redis(log: Path) -> Iterator[ThrowawayRedis]:
    server = ThrowawayRedis(log)
    server.start()
    try:
        yield server
    finally:
        server.stop()


def _wait_for_broker(server: ServerProcess) -> None:
    deadline = time.monotonic() + 60
    while _broker_health(server) != "ok":
        assert time.monotonic() < deadline, "health never saw Redis back"
        time.sleep(0.2)


@pytest.mark.skipif(REDIS_SERVER is None, reason="needs the redis-server binary")
def test_logins_jobs_and_live_fan_out_come_back_with_redis(tmp_path: Path) -> None:
    with postgres_database() as url, throwaway_redis(tmp_path / "redis.log") as broker:
        fixture = _seed(url)
        env = broker_env(PREFIX, url, FORCESKILL_BROKER_URL=broker.url)
        server = ServerProcess(tmp_path / "server.log", env)
        with running([server]):
            assert _broker_health(server) == "ok"
            assert _login(server, fixture)[0] == 200

            broker.stop()
            _assert_broker_down(server, fixture, first_seq=0)

            broker.start()  # the same port: the server's clients reconnect
            _wait_for_broker(server)
            status, body = _login(server, fixture)
            assert status == 200, body

            _, _, jobs_before = _rows(url)
            status, job = _fit(server, fixture)
            assert status == 202, job
            assert job["state"] == "queued"
            _, _, jobs_after = _rows(url)
            assert len(jobs_after) == len(jobs_before) == 1  # the same job, queued again by key
            client = redis.Redis.from_url(broker.url)
            assert client.llen(f"{PREFIX}-jobs:jobs") == 1  # and its message is on its way

            # Live fan-out to other processes resumes: this process publishes on Redis again.
            pubsub = client.pubsub()
            pubsub.psubscribe(f"{PREFIX}:live:*")
            seq, deadline = 1000, time.monotonic() + 60
            while True:
                _send_batches(server, fixture, seq, 1)
                seq += 1
                message = pubsub.get_message(timeout=0.5)
                if message is not None and message["type"] == "pmessage":
                    break
                assert time.monotonic() < deadline, "no live envelope reached Redis"
            assert json.loads(message["data"])["trial_id"] == fixture.live_trial_id
            pubsub.close()
            client.close()
