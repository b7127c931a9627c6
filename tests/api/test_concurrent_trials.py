"""Finding 12: concurrent `POST /trials` on one subject get 201 or 409, never 500, on both DBs."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select
from tests import factories
from tests.conftest import _drop_postgres_database, new_migrated_database_url

from forceskill.api.app import create_app
from forceskill.services.accounts import users
from forceskill.services.accounts.access import ROLE_SCOPES, Principal
from forceskill.services.catalog import trials
from forceskill.settings import Settings
from forceskill.storage.engine import make_engine, make_session_factory, transaction
from forceskill.storage.models import Trial, UserRole

SECRET = "concurrent-trials-" + "s" * 32
CLIENTS = 20
ROUNDS = 5


def _seed(url: str, clients: int) -> tuple[list[str], int]:
    """The small world and a write token per client (one token's rows would serialise the
    requests on its last-used update); returns (tokens, subject id)."""
    with transaction(make_session_factory(make_engine(url))) as session:
        world = factories.build_world(session)
        admin = Principal(user=world.admin, scopes=ROLE_SCOPES[UserRole.ADMIN], via="session")
        tokens = [
            users.create_token(session, SECRET, admin, name=f"t{k}", scopes=["write"]).token
            for k in range(clients)
        ]
        return tokens, world.subject.id


def _post_concurrently(url: str, tokens: list[str], subject_id: int, rounds: int) -> list[int]:
    """A thread per token, released together, each POSTing `rounds` trials; the statuses."""
    app = create_app(Settings(database_url=url, secret_key=SECRET))
    statuses: list[int] = []
    start = threading.Barrier(len(tokens))

    def create(token: str) -> None:
        with TestClient(app, headers={"Authorization": f"Bearer {token}"}) as client:
            start.wait()
            for _ in range(rounds):
                response = client.post("/api/v1/trials", json={"subject_id": subject_id})
                statuses.append(response.status_code)

    threads = [threading.Thread(target=create, args=(token,)) for token in tokens]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    app.state.engine.dispose()
    return statuses


@pytest.mark.parametrize("kind", ["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def test_finding_12_concurrent_creates_are_201_or_409_never_500(kind: str, tmp_path: Path):
    url = new_migrated_database_url(kind, tmp_path)
    try:
        tokens, subject_id = _seed(url, CLIENTS)
        statuses = _post_concurrently(url, tokens, subject_id, rounds=ROUNDS)
        assert len(statuses) == CLIENTS * ROUNDS
        assert set(statuses) <= {201, 409}, statuses
        assert 201 in statuses
        with transaction(make_session_factory(make_engine(url))) as session:
            attempts = list(
                session.scalars(select(Trial.attempt).where(Trial.subject_id == subject_id))
            )
        assert len(attempts) == len(set(attempts)) == statuses.count(201) + 1
    finally:
        if kind == "postgres":
            _drop_postgres_database(url)


@pytest.mark.postgres
def test_finding_12_two_creates_that_read_the_same_attempt_get_201_and_409(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    """Both requests choose their attempt before either inserts (held at a barrier): the
    second insert meets the unique constraint, which must be a 409, not a 500."""
    url = new_migrated_database_url("postgres", tmp_path)
    try:
        tokens, subject_id = _seed(url, 2)
        both_chose = threading.Barrier(2, timeout=60)
        choose = trials.lowest_free_attempt

        def held(taken: set[int]) -> int:
            attempt = choose(taken)
            both_chose.wait()
            return attempt

        monkeypatch.setattr(trials, "lowest_free_attempt", held)
        statuses = _post_concurrently(url, tokens, subject_id, rounds=1)
        assert sorted(statuses) == [201, 409]
    finally:
        _drop_postgres_database(url)
