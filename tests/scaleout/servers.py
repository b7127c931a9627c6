"""Real scale-out parts for the tests (and benchmarks/scale_live.py): a fresh PostgreSQL
database with a seeded site, a fresh Redis prefix, and `forceskill serve` processes on them."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
import uuid
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import psycopg
import pytest
import redis
from tests import factories

from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.accounts.users import create_token
from forceskill.services.broker import redis_client
from forceskill.storage.engine import make_engine, make_session_factory
from forceskill.storage.migrate import upgrade
from forceskill.storage.models import UserRole

SECRET = "scaleout-test-secret-" + "x" * 32
REDIS_URL = os.environ.get("FORCESKILL_TEST_REDIS_URL", "redis://127.0.0.1:6379/0")
POSTGRES_ADMIN_URL = os.environ.get(
    "FORCESKILL_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"
)


def unavailable(what: str) -> None:
    """Skip the test (fail it in CI, where every part is required)."""
    if os.environ.get("CI"):
        pytest.fail(f"{what} is required in CI")
    pytest.skip(f"{what} is not reachable")


def redis_or_skip() -> redis.Redis:
    """A client of the test Redis; skips the test when it is not running."""
    client = redis_client(REDIS_URL)
    try:
        client.ping()
    except redis.RedisError:
        unavailable("Redis on 127.0.0.1:6379")
    return client


@contextmanager
def redis_prefix() -> Iterator[tuple[redis.Redis, str]]:
    """The test Redis and a key prefix nobody else uses; its keys are deleted afterwards."""
    client = redis_or_skip()
    prefix = f"test-{uuid.uuid4().hex[:12]}"
    try:
        yield client, prefix
    finally:
        for pattern in (f"{prefix}:*", f"{prefix}-jobs:*"):  # live, limiter; Dramatiq's queues
            for key in client.scan_iter(match=pattern):
                client.delete(key)
        client.close()


@contextmanager
def postgres_database() -> Iterator[str]:
    """A fresh PostgreSQL database migrated to head, dropped afterwards."""
    admin = POSTGRES_ADMIN_URL.replace("+psycopg", "")
    name = f"forceskill_scale_{uuid.uuid4().hex[:10]}"
    try:
        with psycopg.connect(admin, autocommit=True, connect_timeout=3) as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
    except psycopg.OperationalError:
        unavailable("PostgreSQL on 127.0.0.1:5432")
    url = POSTGRES_ADMIN_URL.rsplit("/", 1)[0] + f"/{name}"
    try:
        upgrade(url)
        yield url
    finally:
        with psycopg.connect(admin, autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@dataclass(frozen=True)
class Site:
    """The seeded site: the test world's accounts, a recording trial and a trainee's token."""

    database_url: str
    trial_id: int
    token: str
    emails: dict[str, str]


def seed_site(database_url: str) -> Site:
    """Accounts (factories.PASSWORD), one recording trial and an ingest + read token."""
    engine = make_engine(database_url)
    try:
        with make_session_factory(engine)() as session:
            world = factories.build_world(session)
            trial = factories.recording_trial(session, world.subject.id)
            principal = Principal(world.trainee, ROLE_SCOPES[UserRole.TRAINEE], "session")
            token = create_token(
                session, SECRET, principal, name="bridge", scopes=["ingest", "read"]
            )
            session.commit()
            emails = {
                "trainee": world.trainee.email,
                "other": world.other_trainee.email,
                "instructor": world.instructor.email,
            }
            return Site(database_url, trial.id, token.token, emails)
    finally:
        engine.dispose()


def free_port() -> int:
    """A TCP port nobody listens on now."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@dataclass
class ServerProcess:
    """One `forceskill serve` process (its own port and log), started with ``env`` on top."""

    log_path: Path
    env: dict[str, str]
    args: Sequence[str] = ()
    port: int = field(default_factory=free_port)
    process: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        """The HTTP base URL."""
        return f"http://127.0.0.1:{self.port}"

    def ws(self, path: str) -> str:
        """The WebSocket URL of ``path`` on this server."""
        return f"ws://127.0.0.1:{self.port}{path}"

    def spawn(self) -> None:
        """Start the process (returns at once; :meth:`wait_ready` waits for it)."""
        with self.log_path.open("ab") as log:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "forceskill.cli", "serve", "--port", str(self.port),
                 *self.args],
                env={**os.environ, "FORCESKILL_SECRET_KEY": SECRET, **self.env},
                stdout=log,
                stderr=log,
            )  # fmt: skip

    def wait_ready(self, timeout: float = 180.0) -> None:
        """Wait until the health route answers (start-up imports are slow on a busy machine)."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                with urllib.request.urlopen(f"{self.url}/api/v1/health", timeout=2) as answer:
                    if json.load(answer)["status"] == "ok":
                        return
            except OSError:
                pass
            if time.monotonic() > deadline or (self.process and self.process.poll() is not None):
                self.stop()
                raise AssertionError(f"the server did not come up; see {self.log_path}")
            time.sleep(0.2)

    def stop(self, sig: int = signal.SIGTERM) -> None:
        """Stop the process (SIGTERM lets uvicorn stop its workers) and wait for it."""
        if self.process is not None and self.process.poll() is None:
            self.process.send_signal(sig)
            try:
                self.process.wait(timeout=60)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=30)


@contextmanager
def running(servers: Sequence[ServerProcess]) -> Iterator[Sequence[ServerProcess]]:
    """Start every server at once, wait for all, stop them all afterwards."""
    try:
        for server in servers:
            server.spawn()
        for server in servers:
            server.wait_ready()
        yield servers
    finally:
        for server in servers:
            server.stop()


def broker_env(prefix: str, database_url: str, **extra: str) -> dict[str, str]:
    """The settings every scale-out process shares."""
    return {
        "FORCESKILL_DATABASE_URL": database_url,
        "FORCESKILL_BROKER_URL": REDIS_URL,
        "FORCESKILL_BROKER_PREFIX": prefix,
        **extra,
    }


def bearer(token: str) -> dict[str, str]:
    """The Authorization header of ``token``."""
    return {"Authorization": f"Bearer {token}"}
