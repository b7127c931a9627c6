"""`forceskill serve --workers N`: refused (and nothing touched) without PostgreSQL and Redis;
with them, N worker processes behind one port share live fan-out and the login limiter."""

from __future__ import annotations

import contextlib
import json
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from tests.scaleout.servers import (
    ServerProcess,
    bearer,
    broker_env,
    postgres_database,
    redis_prefix,
    running,
    seed_site,
)
from websockets.sync.client import ClientConnection, connect

from forceskill import cli
from forceskill.services.broker.login_limiter import key_digest


@pytest.mark.parametrize(
    ("database", "broker", "missing"),
    [
        ("sqlite", None, ["PostgreSQL", "Redis"]),
        ("sqlite", "redis://127.0.0.1:6379/0", ["PostgreSQL"]),
        ("postgresql+psycopg://postgres@127.0.0.1:5432/nowhere", None, ["Redis"]),
    ],
)
def test_several_workers_are_refused_without_postgres_and_redis(
    database: str,
    broker: str | None,
    missing: list[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("FORCESKILL_BROKER_URL", raising=False)
    if broker is not None:
        monkeypatch.setenv("FORCESKILL_BROKER_URL", broker)
    url = str(tmp_path / "site.db") if database == "sqlite" else database
    assert cli.main(["serve", "--workers", "2", "--database", url]) == 2
    message = capsys.readouterr().err
    for name in missing:
        assert name in message
    assert "--workers 2" in message and "docs/deployment.md" in message
    assert list(tmp_path.iterdir()) == []  # no database created, no key file written


@pytest.mark.parametrize("workers", ["0", "33", "-1", "two", "1.5"])
def test_the_worker_count_is_bounded(workers: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as refused:
        cli.main(["serve", "--workers", workers])
    assert refused.value.code == 2
    assert "from 1 to 32" in capsys.readouterr().err


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid`` (from /proc)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def _fail_login(server: ServerProcess, email: str) -> int:
    """A login with a wrong password: its status."""
    body = json.dumps({"email": email, "password": "wrong password!"}).encode()
    request = urllib.request.Request(
        f"{server.url}/api/v1/auth/login", body, {"Content-Type": "application/json"}
    )
    try:
        with urllib.request.urlopen(request, timeout=60) as answer:
            return answer.status
    except urllib.error.HTTPError as refused:
        return refused.code


@pytest.mark.postgres
@pytest.mark.timeout(600)
def test_two_workers_behind_one_port_share_live_and_the_limiter(tmp_path: Path) -> None:
    with redis_prefix() as (client, prefix), postgres_database() as url:
        site = seed_site(url)
        env = broker_env(prefix, url, FORCESKILL_LOGIN_ATTEMPTS_PER_MINUTE="20")
        server = ServerProcess(tmp_path / "workers.log", env, args=["--workers", "2"])
        with running([server]):
            assert server.process is not None
            deadline = time.monotonic() + 120
            while len(_children(server.process.pid)) < 2:
                assert time.monotonic() < deadline, "uvicorn did not start two workers"
                time.sleep(0.2)
            # Failures spread over whichever worker accepts each connection add up in Redis.
            email = site.emails["other"]
            assert [_fail_login(server, email) for _ in range(6)] == [401] * 6
            counted = client.hget(f"{prefix}:login:count", key_digest(f"{email}|127.0.0.1"))
            assert counted == b"6"
            # Live sockets on any worker see one session's events, through Redis when needed.
            path = f"/api/v1/live/trials/{site.trial_id}"
            headers = bearer(site.token)
            with contextlib.ExitStack() as stack:
                sockets = [
                    stack.enter_context(connect(server.ws(path), additional_headers=headers))
                    for _ in range(4)
                ]
                for socket in sockets:
                    assert json.loads(socket.recv(timeout=60))["type"] == "hello"
                with connect(server.ws("/api/v1/ingest/bridge"), additional_headers=headers) as b:
                    _stream_until_everyone_saw_a_sample(b, sockets, site.trial_id)


def _stream_until_everyone_saw_a_sample(
    bridge: ClientConnection, sockets: list[ClientConnection], trial_id: int
) -> None:
    """Send one-sample batches until each live socket has received samples (120 s deadline)."""
    waiting = list(sockets)
    deadline = time.monotonic() + 120
    seq = 0
    while waiting:
        assert time.monotonic() < deadline, f"{len(waiting)} live sockets never saw a sample"
        batch = {
            "stream_id": "workers",
            "trial_id": trial_id,
            "first_seq": seq,
            "samples": [[seq, seq * 33_333, 10_000_000, 5_000_000, 0]],
        }
        bridge.send(json.dumps(batch))
        assert json.loads(bridge.recv(timeout=60))["type"] == "ack"
        seq += 1
        for socket in list(waiting):
            try:
                message = json.loads(socket.recv(timeout=0.2))
            except TimeoutError:
                continue
            if message["type"] == "samples":
                waiting.remove(socket)
