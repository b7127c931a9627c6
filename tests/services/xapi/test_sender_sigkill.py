"""A `forceskill serve` SIGKILLed after the LRS stored a statement but before the server heard
so, restarted: every statement arrives once. Between server and LRS a proxy forwards each PUT
to ralph and then holds the answer, so the first server can never mark anything sent."""

from __future__ import annotations

import json
import signal
import threading
import time
import urllib.request
from collections.abc import Callable, Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest
from sqlalchemy import select
from tests import factories
from tests.databases import new_migrated_sqlite
from tests.lrs import PASSWORD, USERNAME, Ralph
from tests.scaleout.servers import SECRET, ServerProcess, bearer

from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.accounts.users import create_token
from forceskill.storage.engine import make_engine, make_session_factory
from forceskill.storage.models import UserRole
from forceskill.storage.models_xapi import OutboxState, XapiStatement


class HoldingProxy(ThreadingHTTPServer):
    """Forwards each PUT to the LRS, notes its statement id, then never answers."""

    daemon_threads = True

    def __init__(self, upstream: str) -> None:
        super().__init__(("127.0.0.1", 0), _Handler)
        self.upstream = upstream
        self.forwarded: list[str] = []
        self.release = threading.Event()

    @property
    def endpoint(self) -> str:
        return f"http://127.0.0.1:{self.server_address[1]}/xAPI/"


class _Handler(BaseHTTPRequestHandler):
    server: HoldingProxy

    def do_PUT(self) -> None:  # http.server names its handlers so
        body = self.rfile.read(int(self.headers["Content-Length"]))
        headers = {k: self.headers[k] for k in ("Content-Type", "Authorization",
                                                 "X-Experience-API-Version")}  # fmt: skip
        forward = urllib.request.Request(
            self.server.upstream + self.path.removeprefix("/xAPI/"), body, headers, method="PUT"
        )
        with urllib.request.urlopen(forward, timeout=30):
            self.server.forwarded.append(json.loads(body)["id"])  # the LRS stored it
        self.server.release.wait(120)  # the sender waits for an answer that never comes

    def log_message(self, *args: object) -> None:
        pass


@pytest.fixture
def proxy(ralph: Ralph) -> Iterator[HoldingProxy]:
    server = HoldingProxy(ralph.endpoint)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield server
    server.release.set()
    server.shutdown()
    server.server_close()


def seed(url: str) -> tuple[factories.World, str]:
    """The test world in a fresh SQLite file, and an admin's API token."""
    new_migrated_sqlite(url)
    engine = make_engine(url)
    with make_session_factory(engine)() as session:
        world = factories.build_world(session)
        principal = Principal(world.admin, ROLE_SCOPES[UserRole.ADMIN], "session")
        token = create_token(session, SECRET, principal, name="t", scopes=["read", "write"])
        session.commit()
    engine.dispose()
    return world, token.token


def outbox(url: str) -> list[XapiStatement]:
    engine = make_engine(url)
    with make_session_factory(engine)() as session:
        found = list(session.scalars(select(XapiStatement).order_by(XapiStatement.id)))
    engine.dispose()
    return found


def wait_until(condition: Callable[[], bool], what: str, timeout: float = 120) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.1)


def rate(server: ServerProcess, token: str, expert_id: int, trial_id: int) -> None:
    request = urllib.request.Request(
        f"{server.url}/api/v1/ratings",
        json.dumps({"expert_id": expert_id, "trial_id": trial_id, "score": 2.0}).encode(),
        {"Content-Type": "application/json", **bearer(token)},
        method="POST",
    )
    with urllib.request.urlopen(request, timeout=30) as answer:
        assert answer.status == 201


def test_a_sigkill_between_write_and_acknowledgement_delivers_each_once(
    tmp_path: Path, ralph: Ralph, proxy: HoldingProxy
):
    url = f"sqlite:///{tmp_path / 'site.db'}"
    world, token = seed(url)
    env = {
        "FORCESKILL_DATABASE_URL": url,
        "FORCESKILL_XAPI_USERNAME": USERNAME,
        "FORCESKILL_XAPI_PASSWORD": PASSWORD,
        "FORCESKILL_XAPI_TIMEOUT_S": "2",  # a claim's lease: 6 s
        "FORCESKILL_XAPI_RETRY_BACKOFF_S": "0.1",
    }
    first = ServerProcess(
        tmp_path / "first.log", env | {"FORCESKILL_XAPI_ENDPOINT": proxy.endpoint}
    )
    first.spawn()
    try:
        first.wait_ready()
        for trial in (world.trial, world.other_trial):
            rate(first, token, world.expert.id, trial.id)
        wait_until(lambda: len(proxy.forwarded) >= 1, "the LRS to store a statement")
        first.stop(signal.SIGKILL)
    finally:
        first.stop(signal.SIGKILL)
    written = outbox(url)
    assert len(written) == 2
    assert all(row.state is OutboxState.PENDING for row in written)  # none acknowledged
    assert len(ralph.with_id(proxy.forwarded[0])) == 1  # yet the LRS holds the first

    second = ServerProcess(
        tmp_path / "second.log", env | {"FORCESKILL_XAPI_ENDPOINT": ralph.endpoint}
    )
    second.spawn()
    try:
        second.wait_ready()
        wait_until(lambda: all(r.state is OutboxState.SENT for r in outbox(url)), "delivery")
    finally:
        second.stop()
    ids = sorted(row.statement_id for row in written)
    assert sorted(s["id"] for s in ralph.statements()) == ids  # each once, nothing else
    assert all(len(ralph.with_id(i)) == 1 for i in ids)
