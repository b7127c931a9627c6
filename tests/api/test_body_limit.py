"""Finding 4 (HTTP): the body limit counts streamed bytes, so chunked transfer cannot bypass it."""

from __future__ import annotations

import http.client
import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import func, select
from starlette.types import Message
from tests.databases import new_migrated_sqlite
from tests.event_loop import run_coroutine

from forceskill.api.body_limit import BodyLimit
from forceskill.services.accounts.security import hash_password
from forceskill.storage.engine import make_engine, make_session_factory, transaction
from forceskill.storage.models import LoginSession, User, UserRole

LIMIT = 1000
EMAIL = "chunky@test.local"
PASSWORD = "a long enough passphrase"
APP_MODULE = """
from forceskill.api.app import create_app
from forceskill.settings import Settings

app = create_app(Settings())
"""


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture
def server(tmp_path: Path) -> Iterator[tuple[int, str]]:
    """A real uvicorn on 127.0.0.1 with FORCESKILL_MAX_UPLOAD_BYTES=1000 and one user."""
    url = f"sqlite:///{tmp_path / 'limit.db'}"
    new_migrated_sqlite(url)
    with transaction(make_session_factory(make_engine(url))) as session:
        session.add(
            User(
                email=EMAIL,
                display_name="chunky",
                role=UserRole.TRAINEE,
                password_hash=hash_password(PASSWORD),
            )
        )
    (tmp_path / "limit_app.py").write_text(APP_MODULE)
    port = _free_port()
    env = os.environ | {
        "FORCESKILL_DATABASE_URL": url,
        "FORCESKILL_SECRET_KEY": "body-limit-test-" + "k" * 32,
        "FORCESKILL_MAX_UPLOAD_BYTES": str(LIMIT),
    }
    command = [sys.executable, "-m", "uvicorn", "limit_app:app", "--app-dir", str(tmp_path)]
    command += ["--host", "127.0.0.1", "--port", str(port), "--log-level", "warning"]
    process = subprocess.Popen(command, env=env)
    try:
        deadline = time.monotonic() + 120
        while True:
            assert process.poll() is None, "uvicorn exited"
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=1):
                    break
            except OSError:
                assert time.monotonic() < deadline, "uvicorn did not start"
                time.sleep(0.2)
        yield port, url
    finally:
        process.terminate()
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:  # a connection still open delays a graceful exit
            process.kill()
            process.wait()


def _login_body(pad: int) -> bytes:
    """Valid login JSON padded with `pad` spaces of whitespace."""
    return json.dumps({"email": EMAIL, "password": PASSWORD}).encode() + b" " * pad


def _chunked_post(port: int, chunks: list[bytes], *, finish: bool) -> http.client.HTTPResponse:
    """POST /api/v1/auth/login with Transfer-Encoding: chunked; `finish` sends the last chunk."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
    conn.putrequest("POST", "/api/v1/auth/login")
    conn.putheader("Content-Type", "application/json")
    conn.putheader("Transfer-Encoding", "chunked")
    conn.endheaders()
    for data in chunks:
        conn.send(f"{len(data):x}\r\n".encode() + data + b"\r\n")
    if finish:
        conn.send(b"0\r\n\r\n")
    return conn.getresponse()


def _sessions(url: str) -> int:
    with transaction(make_session_factory(make_engine(url))) as session:
        return session.scalar(select(func.count()).select_from(LoginSession)) or 0


def test_finding_4_chunked_body_over_the_limit_is_413_and_the_route_never_runs(server):
    port, url = server
    small = _login_body(10)
    allowed = _chunked_post(port, [small[:20], small[20:]], finish=True)
    assert allowed.status == 200  # the same route, chunked, under the limit: it logs in
    assert _sessions(url) == 1

    body = _login_body(LIMIT)[: LIMIT + 1]  # one byte over the limit; the rest is never sent
    chunks = [body[k : k + 300] for k in range(0, len(body), 300)]
    refused = _chunked_post(port, chunks, finish=False)
    assert refused.status == 413
    error = json.loads(refused.read())["error"]
    assert error["code"] == "payload_too_large"
    assert str(LIMIT) in error["message"]
    assert _sessions(url) == 1  # the login route did not run


class _Recorder:
    """An inner ASGI app that reads the whole body, then answers 200 (as a route would)."""

    def __init__(self) -> None:
        self.completed = False

    async def __call__(self, scope, receive, send) -> None:  # type: ignore[no-untyped-def]
        while (await receive()).get("more_body", False):
            pass
        self.completed = True
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"ok"})


async def _run(headers: list[tuple[bytes, bytes]], parts: list[bytes]) -> tuple[list, int, bool]:
    inner = _Recorder()
    middleware = BodyLimit(inner, max_bytes=LIMIT)
    sent: list[Message] = []
    pulled = 0

    async def receive() -> Message:
        nonlocal pulled
        pulled += 1
        more = pulled < len(parts)
        return {"type": "http.request", "body": parts[pulled - 1], "more_body": more}

    async def send(message: Message) -> None:
        sent.append(message)

    scope = {"type": "http", "method": "POST", "path": "/", "headers": headers}
    await middleware(scope, receive, send)
    return sent, pulled, inner.completed


def test_finding_4_the_middleware_stops_reading_at_the_limit():
    parts = [b"x" * 400] * 10  # 4000 bytes offered, 1000 allowed
    sent, pulled, completed = run_coroutine(_run([(b"transfer-encoding", b"chunked")], parts))
    assert sent[0]["status"] == 413
    assert pulled == 3  # 1200 bytes read; the remaining 7 parts were never pulled
    assert not completed
    body = json.loads(sent[1]["body"])
    assert body["error"]["code"] == "payload_too_large"


def test_finding_4_a_declared_length_over_the_limit_is_refused_unread():
    sent, pulled, completed = run_coroutine(_run([(b"content-length", b"5000")], [b"x" * 5000]))
    assert (sent[0]["status"], pulled, completed) == (413, 0, False)


def test_a_body_within_the_limit_passes_through():
    sent, pulled, completed = run_coroutine(_run([], [b"x" * 500, b"y" * 500]))
    assert (sent[0]["status"], pulled, completed) == (200, 2, True)
