"""Shared fixtures: a migrated database per backend (SQLite file, real PostgreSQL), a rolled-back
transaction per test, the app bound to it, and logged-in clients per role."""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import Connection, Engine
from sqlalchemy.orm import Session, sessionmaker

from forceskill.api.app import create_app
from forceskill.settings import Settings
from forceskill.storage.engine import make_engine
from forceskill.storage.migrate import upgrade
from tests import factories
from tests.browser import browser, camera_browser, camera_page, page, playwright_driver
from tests.databases import new_migrated_postgres, new_migrated_sqlite

# one Playwright for e2e and packaging tests: one chromium, and one with a fake camera
__all__ = ["browser", "camera_browser", "camera_page", "page", "playwright_driver"]

POSTGRES_ADMIN_URL = os.environ.get(
    "FORCESKILL_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"
)


def _postgres_available() -> bool:
    try:
        import psycopg

        with psycopg.connect(POSTGRES_ADMIN_URL.replace("+psycopg", ""), connect_timeout=3):
            return True
    except Exception:
        return False


def _create_postgres_database() -> str:
    import psycopg

    name = f"forceskill_test_{uuid.uuid4().hex[:10]}"
    with psycopg.connect(POSTGRES_ADMIN_URL.replace("+psycopg", ""), autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    return POSTGRES_ADMIN_URL.rsplit("/", 1)[0] + f"/{name}"


def _drop_postgres_database(url: str) -> None:
    import psycopg

    name = url.rsplit("/", 1)[1]
    with psycopg.connect(POSTGRES_ADMIN_URL.replace("+psycopg", ""), autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def _require_postgres() -> None:
    """Fail in CI, else skip the test, when the PostgreSQL server is not reachable."""
    if not _postgres_available():
        if os.environ.get("CI"):
            pytest.fail("PostgreSQL on 127.0.0.1:5432 is required in CI")
        pytest.skip("PostgreSQL on 127.0.0.1:5432 is not reachable")


def new_database_url(kind: str, folder: Path) -> str:
    """A fresh, empty database of `kind`; PostgreSQL is required in CI, else skipped if absent."""
    if kind == "sqlite":
        return f"sqlite:///{folder / f'test-{uuid.uuid4().hex[:8]}.db'}"
    _require_postgres()
    return _create_postgres_database()


def new_migrated_database_url(kind: str, folder: Path) -> str:
    """A fresh database of `kind` at the newest revision, copied from one this process migrated
    (tests/databases.py); skipped without PostgreSQL as `new_database_url` is."""
    if kind == "sqlite":
        url = f"sqlite:///{folder / f'test-{uuid.uuid4().hex[:8]}.db'}"
        new_migrated_sqlite(url)
        return url
    _require_postgres()
    return new_migrated_postgres(POSTGRES_ADMIN_URL, f"forceskill_test_{uuid.uuid4().hex[:10]}")


class MigratedDatabases:
    """One migrated database per backend, made on first use and kept until the session ends:
    a worker whose files alternate between backends (pytest-xdist) migrates each only once."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.urls: dict[str, str] = {}

    def url(self, kind: str) -> str:
        if kind not in self.urls:
            url = new_database_url(kind, self.folder)
            upgrade(url)
            self.urls[kind] = url
        return self.urls[kind]

    def drop(self) -> None:
        if "postgres" in self.urls:
            _drop_postgres_database(self.urls.pop("postgres"))


@pytest.fixture(scope="session")
def migrated_databases(tmp_path_factory: pytest.TempPathFactory) -> Iterator[MigratedDatabases]:
    databases = MigratedDatabases(tmp_path_factory.mktemp("db"))
    yield databases
    databases.drop()


@pytest.fixture(
    scope="session", params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)]
)
def database_url(request: pytest.FixtureRequest, migrated_databases: MigratedDatabases) -> str:
    return migrated_databases.url(request.param)


@pytest.fixture(scope="session")
def engine(database_url: str) -> Iterator[Engine]:
    engine = make_engine(database_url)
    yield engine
    engine.dispose()


@pytest.fixture
def connection(engine: Engine) -> Iterator[Connection]:
    """An outer transaction rolled back after the test, whatever the test committed."""
    with engine.connect() as connection:
        outer = connection.begin()
        yield connection
        outer.rollback()


@pytest.fixture
def session_factory(connection: Connection) -> sessionmaker[Session]:
    return sessionmaker(
        bind=connection, join_transaction_mode="create_savepoint", expire_on_commit=False
    )


@pytest.fixture
def session(session_factory: sessionmaker[Session]) -> Iterator[Session]:
    with session_factory() as session:
        yield session


@pytest.fixture
def settings(database_url: str, tmp_path: Path) -> Settings:
    return Settings(
        database_url=database_url,
        secret_key="test-secret-key-" + "x" * 32,
        max_upload_bytes=2_000_000,
        login_attempts_per_minute=5,
    )


@pytest.fixture
def app(settings: Settings, session_factory: sessionmaker[Session]):  # type: ignore[no-untyped-def]
    app = create_app(settings)
    app.state.engine.dispose()
    app.state.session_factory = session_factory
    return app


@pytest.fixture
def client(app) -> Iterator[TestClient]:  # type: ignore[no-untyped-def]
    with TestClient(app, raise_server_exceptions=False) as client:
        yield client


@pytest.fixture
def world(session: Session) -> factories.World:
    """Two cohorts, an admin, an instructor of cohort 1, two trainees with subjects and trials."""
    world = factories.build_world(session)
    session.commit()
    return world


SLOW_FIRST = ("tests/packaging/", "tests/e2e/", "tests/scaleout/")  # long waits: hand out first


@pytest.hookimpl(trylast=True)  # after pytest's own reordering, before xdist reads the groups
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Under pytest-xdist (``--dist loadgroup``): a file's tests stay on one worker, so its
    module fixtures (servers, fitted models) are made once; all packaging tests share the one
    wheel venv. The slow folders come first (with ``--no-loadscope-reorder``)."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return

    def file_of(item: pytest.Item) -> str:
        return item.nodeid.split("::", 1)[0]  # relative to the rootdir, like SLOW_FIRST

    def folder_rank(item: pytest.Item) -> int:
        path = file_of(item)
        return next((i for i, f in enumerate(SLOW_FIRST) if path.startswith(f)), len(SLOW_FIRST))

    for item in items:
        path = file_of(item)
        group = "tests/packaging" if path.startswith(SLOW_FIRST[0]) else path
        item.add_marker(pytest.mark.xdist_group(group))
    items.sort(key=folder_rank)


def login_client(app, email: str) -> TestClient:  # type: ignore[no-untyped-def]
    client = TestClient(app, raise_server_exceptions=False)
    response = client.post(
        "/api/v1/auth/login", json={"email": email, "password": factories.PASSWORD}
    )
    assert response.status_code == 200, response.text
    client.headers["X-CSRF-Token"] = response.json()["csrf_token"]
    return client


@pytest.fixture
def as_admin(app, world):  # type: ignore[no-untyped-def]
    return login_client(app, world.admin.email)


@pytest.fixture
def as_instructor(app, world):  # type: ignore[no-untyped-def]
    return login_client(app, world.instructor.email)


@pytest.fixture
def as_trainee(app, world):  # type: ignore[no-untyped-def]
    return login_client(app, world.trainee.email)
