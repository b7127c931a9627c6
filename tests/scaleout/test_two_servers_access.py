"""Issue 21 row 2 across processes: an admin's change on process A closes, within the re-check,
the live socket an instructor holds open on process B (two real `forceskill serve` processes on
one PostgreSQL database and one Redis prefix); B learns it from the database alone."""

from __future__ import annotations

import json
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
from sqlalchemy import select
from tests.scaleout.servers import (
    SECRET,
    ServerProcess,
    Site,
    bearer,
    broker_env,
    postgres_database,
    redis_prefix,
    running,
    seed_site,
)
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.accounts.users import create_token
from forceskill.storage.engine import make_engine, make_session_factory
from forceskill.storage.models import User, UserRole

pytestmark = [pytest.mark.postgres, pytest.mark.timeout(600)]

GUARD_S = 60.0
"""How long a receive may wait before the test fails instead of hanging (not a latency bound)."""


@dataclass
class TwoServers:
    """Both processes and the seeded site."""

    site: Site
    a: ServerProcess
    b: ServerProcess


@pytest.fixture(scope="module")
def two(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TwoServers]:
    folder = tmp_path_factory.mktemp("two-servers-access")
    with redis_prefix() as (_, prefix), postgres_database() as url:
        site = seed_site(url)
        env = broker_env(prefix, url)
        a = ServerProcess(folder / "a.log", env)
        b = ServerProcess(folder / "b.log", env)
        with running([a, b]):
            yield TwoServers(site, a, b)


def tokens(site: Site) -> tuple[int, str, str]:
    """(the instructor's id, their read token, an admin token), made in the database."""
    engine = make_engine(site.database_url)
    try:
        with make_session_factory(engine)() as session:
            by_email = {u.email: u for u in session.scalars(select(User))}
            instructor = by_email[site.emails["instructor"]]
            admin = next(u for u in by_email.values() if u.role is UserRole.ADMIN)
            made = []
            for user, scopes in ((instructor, ["read"]), (admin, ["admin"])):
                principal = Principal(user, ROLE_SCOPES[user.role], "session")
                made.append(create_token(session, SECRET, principal, name="t", scopes=scopes))
            session.commit()
            return instructor.id, made[0].token, made[1].token
    finally:
        engine.dispose()


def patch(server: ServerProcess, path: str, body: dict, token: str) -> int:
    request = urllib.request.Request(
        f"{server.url}{path}",
        data=json.dumps(body).encode(),
        method="PATCH",
        headers={**bearer(token), "Content-Type": "application/json"},
    )
    with urllib.request.urlopen(request, timeout=GUARD_S) as answer:
        return answer.status


def test_a_demotion_on_a_closes_the_instructors_live_socket_on_b(two: TwoServers) -> None:
    instructor_id, instructor, admin = tokens(two.site)
    path = f"/api/v1/live/trials/{two.site.trial_id}"
    with connect(two.b.ws(path), additional_headers=bearer(instructor)) as live:
        assert json.loads(live.recv(timeout=GUARD_S))["type"] == "hello"
        assert patch(two.a, f"/api/v1/users/{instructor_id}", {"role": "trainee"}, admin) == 200
        error = json.loads(live.recv(timeout=GUARD_S))
        with pytest.raises(ConnectionClosed) as closed:
            live.recv(timeout=GUARD_S)
    assert error["type"] == "error" and error["code"] == "not_found"
    assert closed.value.rcvd is not None
    assert (closed.value.rcvd.code, closed.value.rcvd.reason) == (4404, "not_found")
